//! The PU-GAN evaluation protocol for upsampling (as in the PU-GCN evaluation code): meshes
//! normalised to the unit sphere, Poisson-disk input and ground truth, prediction and ground
//! truth each re-normalised; Chamfer and Hausdorff distances on squared nearest-neighbour
//! distances, P2F as the mean point-to-mesh distance. Also the simplest baseline (B0).

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::linalg::solve;
use crate::core::mesh::{MeshIndex, TriMesh};
use crate::core::spatial::KdTree;

/// Scores of one upsampled cloud (unit-sphere units, not yet ×10⁻³).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct PuScore {
    /// Mean squared nearest distance prediction→truth plus truth→prediction.
    pub cd: f64,
    /// Largest squared nearest distance one way plus the largest the other way.
    pub hd: f64,
    /// Mean distance of the predicted points to the mesh.
    pub p2f: f64,
    /// The prediction→truth half of `cd`.
    pub cd_to_truth: f64,
    /// The truth→prediction half of `cd` (large where the prediction leaves holes).
    pub cd_from_truth: f64,
    /// CD with the prediction moved and scaled by the truth's centre and scale instead of its
    /// own: the part of `cd` that the prediction's spread over the surface decides, without
    /// what its own centre and farthest point add through the re-normalisation.
    pub cd_shared: f64,
}

/// Centre (the vertex mean) and scale (the largest vertex distance from it) of the mesh.
fn sphere_of(points: &[Vec3]) -> (Vec3, f32) {
    let n = points.len().max(1) as f64;
    let c = points
        .iter()
        .fold(glam::DVec3::ZERO, |a, p| a + p.as_dvec3())
        / n;
    let c = c.as_vec3();
    let r = points.iter().map(|p| p.distance(c)).fold(0f32, f32::max);
    (c, if r > 0.0 { r } else { 1.0 })
}

/// The points moved and scaled so their vertex mean is the origin and the farthest is at 1.
pub fn unit_sphere(points: &[Vec3]) -> Vec<Vec3> {
    let (c, r) = sphere_of(points);
    points.iter().map(|p| (*p - c) / r).collect()
}

/// The mesh normalised to the unit sphere by its vertices.
pub fn unit_mesh(mesh: &TriMesh) -> TriMesh {
    TriMesh {
        vertices: unit_sphere(&mesh.vertices),
        faces: mesh.faces.clone(),
    }
}

fn squared_nearest(a: &[Vec3], b: &KdTree) -> Vec<f64> {
    a.par_iter()
        .map(|p| b.knn(*p, 1).first().map_or(0.0, |r| r.1 as f64))
        .collect()
}

/// CD and HD of `pred` against `truth` (each re-normalised first) and P2F of `pred` (as given)
/// against `mesh`.
pub fn score(pred: &[Vec3], truth: &[Vec3], mesh: &MeshIndex) -> PuScore {
    let (c, r) = sphere_of(truth);
    let in_truth_frame = |v: &[Vec3]| -> Vec<Vec3> { v.iter().map(|q| (*q - c) / r).collect() };
    let (p, t) = (unit_sphere(pred), in_truth_frame(truth));
    let truth_tree = KdTree::new(&t);
    let pt = squared_nearest(&p, &truth_tree);
    let tp = squared_nearest(&t, &KdTree::new(&p));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let shared = in_truth_frame(pred);
    let cd_shared = mean(&squared_nearest(&shared, &truth_tree))
        + mean(&squared_nearest(&t, &KdTree::new(&shared)));
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let p2f: Vec<f64> = pred
        .par_iter()
        .map(|q| mesh.closest(*q).distance as f64)
        .collect();
    PuScore {
        cd: mean(&pt) + mean(&tp),
        hd: max(&pt) + max(&tp),
        p2f: mean(&p2f),
        cd_to_truth: mean(&pt),
        cd_from_truth: mean(&tp),
        cd_shared,
    }
}

/// Farthest-point selection of `m` of `cand`, away from `fixed` and from each other; ties go to
/// the lower index.
pub fn farthest_points(fixed: &[Vec3], cand: &[Vec3], m: usize) -> Vec<usize> {
    let tree = KdTree::new(fixed);
    let mut dist: Vec<f32> = cand
        .par_iter()
        .map(|p| tree.knn(*p, 1).first().map_or(f32::MAX, |r| r.1))
        .collect();
    let mut out = Vec::with_capacity(m.min(cand.len()));
    for _ in 0..m.min(cand.len()) {
        let (best, _) =
            dist.iter().enumerate().fold(
                (0, -1.0f32),
                |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc },
            );
        out.push(best);
        let b = cand[best];
        dist.par_iter_mut().zip(cand).for_each(|(d, p)| {
            *d = d.min(p.distance_squared(b));
        });
    }
    out
}

/// Baseline B0: the input, then midpoints to each point's `k` nearest neighbours thinned by
/// farthest-point selection, `factor` × the input's points in all.
pub fn midpoints(positions: &[Vec3], factor: usize, k: usize) -> Vec<Vec3> {
    let tree = KdTree::new(positions);
    let mut cand: Vec<Vec3> = Vec::new();
    for (i, p) in positions.iter().enumerate() {
        for (j, _) in tree.knn(*p, k + 1) {
            // Each pair once.
            if (j as usize) > i {
                cand.push((*p + positions[j as usize]) * 0.5);
            }
        }
    }
    let want = (factor.saturating_sub(1)) * positions.len();
    let pick = farthest_points(positions, &cand, want);
    let mut out = positions.to_vec();
    out.extend(pick.into_iter().map(|i| cand[i]));
    out
}

/// Baseline B1: the points after the first `keep` (the input) projected onto a quadric (jet of
/// order 2) fitted to their `k` nearest input points, in the PCA frame of those neighbours.
pub fn jet_project(points: &[Vec3], keep: usize, k: usize) -> Vec<Vec3> {
    let input = &points[..keep.min(points.len())];
    let tree = KdTree::new(input);
    let moved: Vec<Vec3> = points[input.len()..]
        .par_iter()
        .map(|q| {
            let nb: Vec<u32> = tree.knn(*q, k).into_iter().map(|(j, _)| j).collect();
            jet(input, &nb, *q).unwrap_or(*q)
        })
        .collect();
    let mut out = input.to_vec();
    out.extend(moved);
    out
}

/// `q` moved along the neighbours' PCA normal onto their least-squares quadric h(u, v); None
/// when the fit is singular (fewer than 6 neighbours, or all on a curve).
fn jet(positions: &[Vec3], nb: &[u32], q: Vec3) -> Option<Vec3> {
    let (c, cov, n) = crate::core::normals::covariance(nb.iter().map(|&j| positions[j as usize]));
    if n < 6 {
        return None;
    }
    let (_, axes) = crate::core::normals::sym_eigen(cov);
    let (w, t) = (axes[0], axes[2]);
    if w == Vec3::ZERO || t == Vec3::ZERO {
        return None;
    }
    let b = w.cross(t);
    // Neighbourhood scale, so the normal equations stay well conditioned.
    let scale = nb
        .iter()
        .map(|&j| positions[j as usize].distance(c))
        .fold(0f32, f32::max)
        .max(1e-12);
    let basis = |p: Vec3| {
        let d = (p - c) / scale;
        let (u, v) = (d.dot(t) as f64, d.dot(b) as f64);
        ([1.0, u, v, u * u, u * v, v * v], d.dot(w) as f64)
    };
    let mut m = [[0f64; 6]; 6];
    let mut y = [0f64; 6];
    for &j in nb {
        let (x, h) = basis(positions[j as usize]);
        for r in 0..6 {
            for cc in 0..6 {
                m[r][cc] += x[r] * x[cc];
            }
            y[r] += x[r] * h;
        }
    }
    let a = solve(m, y)?;
    let (x, _) = basis(q);
    let h: f64 = x.iter().zip(&a).map(|(x, a)| x * a).sum();
    let d = (q - c) / scale;
    Some(c + (t * d.dot(t) + b * d.dot(b) + w * h as f32) * scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_poisson;
    use crate::core::shapes;

    #[test]
    fn a_fresh_sample_scores_better_than_a_shrunken_one_and_p2f_sees_the_offset() {
        let mesh = unit_mesh(&shapes::icosphere(2.0, 5));
        let idx = MeshIndex::new(mesh.clone()).unwrap();
        let truth = sample_poisson(&mesh, 4000, 1).positions;
        let fresh = sample_poisson(&mesh, 4000, 2).positions;
        let off: Vec<Vec3> = fresh.iter().map(|p| *p * 1.02).collect();
        let a = score(&fresh, &truth, &idx);
        let b = score(&off, &truth, &idx);
        // Re-normalising takes out a uniform scale: CD stays, P2F sees the 2%.
        assert!((a.cd - b.cd).abs() < 0.05 * a.cd, "{a:?} {b:?}");
        assert!(a.p2f < 0.002 && (b.p2f - 0.02).abs() < 0.003, "{a:?} {b:?}");
        assert!(a.hd >= a.cd);
        assert!((a.cd_to_truth + a.cd_from_truth - a.cd).abs() < 1e-12);
        assert!((a.cd_shared - a.cd).abs() < 0.05 * a.cd, "{a:?}");
    }

    #[test]
    fn one_stray_point_moves_cd_through_the_normalisation_and_cd_shared_shows_it() {
        let mesh = unit_mesh(&shapes::icosphere(1.0, 5));
        let idx = MeshIndex::new(mesh.clone()).unwrap();
        let truth = sample_poisson(&mesh, 4000, 1).positions;
        let mut pred = sample_poisson(&mesh, 4000, 2).positions;
        let clean = score(&pred, &truth, &idx);
        // A point 10% beyond the surface scales the whole prediction down by 1/1.1 when it is
        // re-normalised: every point then misses the truth, though only one is off.
        pred.push(Vec3::new(0.0, 0.0, 1.1));
        let s = score(&pred, &truth, &idx);
        assert!(s.cd > 3.0 * clean.cd, "{clean:?} {s:?}");
        assert!(s.cd_shared < 1.1 * clean.cd_shared, "{clean:?} {s:?}");
    }

    #[test]
    fn jet_projection_puts_chords_back_on_the_sphere() {
        let mesh = unit_mesh(&shapes::icosphere(1.0, 5));
        let input = sample_poisson(&mesh, 800, 4).positions;
        let b0 = midpoints(&input, 4, 8);
        let b1 = jet_project(&b0, input.len(), 16);
        assert_eq!(&b1[..input.len()], &input[..]);
        let err = |v: &[Vec3]| {
            v[input.len()..]
                .iter()
                .map(|p| (p.length() - 1.0).abs())
                .sum::<f32>()
                / (v.len() - input.len()) as f32
        };
        // The sphere is a quadric: a jet fit removes most of the chords' sag.
        assert!(err(&b1) < 0.25 * err(&b0), "{} vs {}", err(&b1), err(&b0));
    }

    #[test]
    fn midpoints_keep_the_input_and_hit_the_count() {
        let mesh = unit_mesh(&shapes::icosphere(1.0, 4));
        let input = sample_poisson(&mesh, 500, 3).positions;
        let out = midpoints(&input, 4, 8);
        assert_eq!(out.len(), 4 * input.len());
        assert_eq!(&out[..input.len()], &input[..]);
        // Chords of the sphere: inside it, by under a few % of the radius.
        let r: Vec<f32> = out[input.len()..].iter().map(|p| p.length()).collect();
        assert!(
            r.iter().all(|r| *r < 1.0 + 1e-4 && *r > 0.95),
            "{:?}",
            r.iter().fold(2f32, |a, b| a.min(*b))
        );
    }
}
