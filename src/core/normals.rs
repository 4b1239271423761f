//! PCA normals (k nearest neighbours) with consistent orientation by propagation over a
//! minimum spanning tree of the k-NN graph (Hoppe et al. 1992); outward on closed surfaces.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use crate::core::progress::Progress;
use crate::core::spatial::KdTree;

/// Default neighbourhood size for PCA normals.
pub const DEFAULT_K: usize = 30;
/// Neighbours per point in the orientation graph.
const GRAPH_K: usize = 10;

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations.
/// Returns eigenvalues ascending and the matching unit eigenvectors.
pub fn sym_eigen(m: Mat3) -> ([f32; 3], [Vec3; 3]) {
    let mut a = [[0f64; 3]; 3];
    for (i, row) in a.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = m.col(j)[i] as f64;
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0f64]];
    // Converged when the off-diagonal is 1e-12 of the matrix's size, far below f32's
    // resolution: an absolute bound made small matrices (a part in metres) sweep to f64's.
    let size = (0..3).map(|i| a[i][i].powi(2)).sum::<f64>()
        + 2.0 * (a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2));
    for _ in 0..32 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        if off <= 1e-24 * size || off < 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * rp[k] - s * rq[k];
                a[q][k] = s * rp[k] + c * rq[k];
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = idx.map(|i| a[i][i] as f32);
    let vecs =
        idx.map(|i| Vec3::new(v[0][i] as f32, v[1][i] as f32, v[2][i] as f32).normalize_or_zero());
    (vals, vecs)
}

/// Centroid, unnormalised covariance and count of `pts`.
pub fn covariance(pts: impl Iterator<Item = Vec3> + Clone) -> (Vec3, Mat3, usize) {
    let (mut c, mut n) = (Vec3::ZERO, 0usize);
    for p in pts.clone() {
        c += p;
        n += 1;
    }
    if n == 0 {
        return (Vec3::ZERO, Mat3::ZERO, 0);
    }
    c /= n as f32;
    let mut cov = Mat3::ZERO;
    for p in pts {
        let d = p - c;
        cov += Mat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    (c, cov, n)
}

/// Unoriented PCA normal of the points `nbrs` (the smallest principal axis).
pub fn pca_normal(positions: &[Vec3], nbrs: impl Iterator<Item = u32> + Clone) -> Vec3 {
    let (_, cov, n) = covariance(nbrs.map(|i| positions[i as usize]));
    if n < 3 {
        return Vec3::Z;
    }
    let (_, vecs) = sym_eigen(cov);
    if vecs[0] == Vec3::ZERO {
        Vec3::Z
    } else {
        vecs[0]
    }
}

/// Oriented unit normals for every point: PCA over `k` neighbours, then MST propagation.
pub fn compute(positions: &[Vec3], tree: &KdTree, k: usize, progress: &Progress) -> Vec<Vec3> {
    let k = k.max(3);
    let knn: Vec<Vec<u32>> = progress.map_indexed(positions.len(), "normals: neighbours", |i| {
        tree.knn(positions[i], k)
            .into_iter()
            .map(|(j, _)| j)
            .collect()
    });
    let mut normals: Vec<Vec3> = knn
        .par_iter()
        .map(|nb| pca_normal(positions, nb.iter().copied()))
        .collect();
    orient(positions, &knn, &mut normals);
    normals
}

/// PCA normals over `k` neighbours, each flipped to agree with `reference` (normals from a
/// scanner or a mesh): what a model trained on PCA normals must see, in the input's orientation.
pub fn pca_toward(
    positions: &[Vec3],
    tree: &KdTree,
    k: usize,
    reference: &[Vec3],
    progress: &Progress,
) -> Vec<Vec3> {
    pca_toward_reach(positions, tree, k, reference, progress)
        .into_iter()
        .map(|(n, _)| n)
        .collect()
}

/// [`pca_toward`] with each normal's reach: the distance to its `k`-th neighbour (input
/// units), which tells a tile whether its halo held every neighbour.
pub fn pca_toward_reach(
    positions: &[Vec3],
    tree: &KdTree,
    k: usize,
    reference: &[Vec3],
    progress: &Progress,
) -> Vec<(Vec3, f32)> {
    let k = k.max(3);
    progress.map_indexed(positions.len(), "normals: PCA", |i| {
        let nb = tree.knn(positions[i], k);
        let reach = nb.last().map_or(0.0, |(_, d2)| d2.sqrt());
        let n = pca_normal(positions, nb.iter().map(|(j, _)| *j));
        (if n.dot(reference[i]) < 0.0 { -n } else { n }, reach)
    })
}

/// Flips normals to agree along a minimum spanning tree of the symmetric k-NN graph, whose
/// edge weight is 1 − |nᵢ·nⱼ|. Each component starts at its highest point, facing +z.
pub fn orient(positions: &[Vec3], knn: &[Vec<u32>], normals: &mut [Vec3]) {
    let n = positions.len();
    let mut edges: Vec<(u32, u32)> = Vec::with_capacity(n * GRAPH_K * 2);
    for (i, nb) in knn.iter().enumerate() {
        for &j in nb.iter().filter(|&&j| j as usize != i).take(GRAPH_K) {
            edges.push((i as u32, j));
            edges.push((j, i as u32));
        }
    }
    edges.par_sort_unstable();
    edges.dedup();
    let mut start = vec![0usize; n + 1];
    for &(i, _) in &edges {
        start[i as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.sort_by(|&a, &b| {
        positions[b as usize]
            .z
            .total_cmp(&positions[a as usize].z)
            .then(a.cmp(&b))
    });
    let mut done = vec![false; n];
    let mut heap = BinaryHeap::new();
    for &seed in &order {
        if done[seed as usize] {
            continue;
        }
        if normals[seed as usize].z < 0.0 {
            normals[seed as usize] = -normals[seed as usize];
        }
        heap.push(Reverse((0u32, seed, seed)));
        while let Some(Reverse((_, from, to))) = heap.pop() {
            let t = to as usize;
            if done[t] {
                continue;
            }
            done[t] = true;
            if normals[from as usize].dot(normals[t]) < 0.0 {
                normals[t] = -normals[t];
            }
            for &(_, j) in &edges[start[t]..start[t + 1]] {
                if !done[j as usize] {
                    let w = 1.0 - normals[t].dot(normals[j as usize]).abs();
                    // Weights in [0,1] compare correctly as fixed-point integers, which keeps
                    // the heap order total and deterministic.
                    let key = (w.clamp(0.0, 1.0) * 1e9) as u32;
                    heap.push(Reverse((key, to, j)));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::mesh::TriMesh;
    use crate::core::sampling::{add_normal_noise, sample_uniform};
    use crate::core::shapes;

    fn outward_fraction(mesh: &TriMesh, noise_in_delta: f32) -> f32 {
        let mut c = sample_uniform(mesh, 20_000, 3);
        let truth = c.normals.clone().unwrap();
        let tree = KdTree::new(&c.positions);
        let delta = crate::core::spatial::delta(&c.positions, &tree);
        add_normal_noise(&mut c, noise_in_delta * delta, 4);
        let tree = KdTree::new(&c.positions);
        let n = compute(&c.positions, &tree, DEFAULT_K, &Progress::hidden());
        n.iter()
            .zip(&truth)
            .filter(|(a, b)| a.dot(**b) > 0.0)
            .count() as f32
            / n.len() as f32
    }

    #[test]
    fn eigen_solver_recovers_a_rotated_diagonal_matrix() {
        let r = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let m = r * Mat3::from_diagonal(Vec3::new(3.0, 0.5, 2.0)) * r.transpose();
        let (vals, vecs) = sym_eigen(m);
        assert!((vals[0] - 0.5).abs() < 1e-5 && (vals[2] - 3.0).abs() < 1e-5);
        assert!(vecs[0].dot(r.col(1)).abs() > 0.9999);
    }

    #[test]
    fn normals_point_outward_on_noisy_sphere_cube_and_torus() {
        for (name, mesh) in [
            ("sphere", shapes::icosphere(1.0, 4)),
            ("cube", shapes::cube(1.0)),
            ("torus", shapes::torus(1.0, 0.4, 96, 48)),
        ] {
            let f = outward_fraction(&mesh, 1.5);
            assert!(f >= 0.995, "{name}: {f}");
        }
    }
}
