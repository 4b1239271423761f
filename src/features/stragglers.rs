//! Points the smoothing passes left off the surface: an outlier whose neighbourhood had too
//! little weight for a sheet (it stays where it was), or one held on a sheet that ran past
//! the end of its face. The smoothed cloud around such a point is tight, so the point stands
//! out from its nearest neighbours; it goes onto the tangent plane of the nearest point that
//! does not.

use glam::Vec3;
use rayon::prelude::*;

use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::spatial::KdTree;

/// Neighbours a point is compared with.
const K: usize = 16;

/// The local plane is fitted to this many nearest neighbours.
const PLANE_K: usize = 8;

/// A point farther than this from the plane of its nearest neighbours is off the surface, in δ.
/// Chosen on the val split (docs/results.md); 0.7 and 1.0 fixed fewer of the worst points in
/// a prototype on the same outputs.
pub const OFF_PLANE: f32 = 0.5;

/// A point whose `PLANE_K`-th neighbour is this many times farther than its neighbours' is
/// isolated (it may have no plane of its own to be off).
const ISOLATED: f32 = 2.0;

/// The re-projected point stays within this distance of the point it was put beside, in δ:
/// beyond it the tangent plane no longer follows the surface.
const MAX_OFFSET: f32 = 0.5;

/// Moves the points that stand out from their nearest neighbours (`tree` indexes
/// `positions`) onto the tangent plane of the nearest point that does not; points flagged in
/// `keep` stay. `delta` in input units. Returns how many moved.
pub fn reproject(
    positions: &mut [Vec3],
    normals: &mut [Vec3],
    tree: &KdTree,
    keep: &[bool],
    delta: f32,
    progress: &Progress,
) -> usize {
    let n = positions.len();
    if n <= K {
        return 0;
    }
    let pos: &[Vec3] = positions;
    // Per point: its neighbours (itself first), its PLANE_K-th neighbour's distance, and how
    // far it is from its neighbours' plane.
    let local: Vec<([u32; K + 1], f32, f32)> = progress.map_indexed(n, "smooth: stragglers", |i| {
        let mut ids = [i as u32; K + 1];
        let nn = tree.knn(pos[i], K + 1);
        let mut m = 1;
        let mut far = 0.0f32;
        for &(j, d2) in &nn {
            if j as usize == i || m > K {
                continue;
            }
            ids[m] = j;
            if m == PLANE_K {
                far = d2.sqrt();
            }
            m += 1;
        }
        if m <= PLANE_K {
            return (ids, 0.0, 0.0);
        }
        let (c, cov, _) = normals::covariance(ids[1..=PLANE_K].iter().map(|&j| pos[j as usize]));
        let (_, vecs) = normals::sym_eigen(cov);
        (ids, far, (pos[i] - c).dot(vecs[0]).abs())
    });
    let off: Vec<bool> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (ids, far, h) = &local[i];
            if keep[i] || *far == 0.0 {
                return false;
            }
            let mut fars = [0.0f32; K];
            for (f, &j) in fars.iter_mut().zip(&ids[1..]) {
                *f = local[j as usize].1;
            }
            fars.sort_unstable_by(f32::total_cmp);
            *h > OFF_PLANE * delta || *far > ISOLATED * fars[K / 2]
        })
        .collect();
    let mut moved = 0;
    for i in (0..n).filter(|&i| off[i]) {
        // The nearest point that does not stand out; past the K nearest, a wider search.
        let q = local[i].0[1..]
            .iter()
            .map(|&j| j as usize)
            .find(|&j| !off[j])
            .or_else(|| {
                tree.knn(positions[i], 4 * K)
                    .into_iter()
                    .map(|(j, _)| j as usize)
                    .find(|&j| j != i && !off[j])
            });
        let Some(q) = q else { continue };
        let (x, p, nq) = (positions[i], positions[q], normals[q]);
        let h = (x - p).dot(nq);
        let foot = x - h * nq;
        let t = foot - p;
        let cap = MAX_OFFSET * delta;
        positions[i] = if t.length() > cap {
            p + t * (cap / t.length())
        } else {
            foot
        };
        normals[i] = nq;
        moved += 1;
    }
    moved
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A noiseless grid plane z = 0 with spacing 1, n × n points.
    fn plane(n: usize) -> (Vec<Vec3>, Vec<Vec3>) {
        let mut p = Vec::new();
        for i in 0..n {
            for j in 0..n {
                p.push(Vec3::new(i as f32, j as f32, 0.0));
            }
        }
        let nrm = vec![Vec3::Z; p.len()];
        (p, nrm)
    }

    #[test]
    fn a_point_left_off_a_plane_goes_back_onto_it_and_the_plane_does_not_move() {
        let (mut p, mut n) = plane(20);
        let before = p.clone();
        let (a, b) = (7 * 20 + 9, 15 * 20 + 4);
        p[a].z = 3.0; // held off the surface by three spacings
        p[b].z = -12.0; // an outlier with no neighbour near it
        n[a] = Vec3::X;
        let tree = KdTree::new(&p);
        let keep = vec![false; p.len()];
        let moved = reproject(&mut p, &mut n, &tree, &keep, 1.0, &Progress::hidden());
        assert_eq!(moved, 2);
        for i in [a, b] {
            assert!(p[i].z.abs() < 1e-5, "{i}: {:?}", p[i]);
            assert!(p[i].distance(before[i]) < 1.0, "{i}: {:?}", p[i]);
            assert!(n[i].dot(Vec3::Z) > 0.999);
        }
        for i in (0..p.len()).filter(|&i| i != a && i != b) {
            assert_eq!(p[i], before[i], "{i}");
        }
    }

    #[test]
    fn points_on_both_faces_of_a_sharp_edge_stay_on_their_faces() {
        // Two faces of a right-angled edge, spacing 1: z = 0 for x ≤ 0 and x = 0 for z ≥ 0.
        // The points on the edge line are off their neighbours' (tilted) plane, so they move,
        // but only along a face.
        let mut p = Vec::new();
        let mut n = Vec::new();
        for j in 0..20 {
            for i in 0..12 {
                p.push(Vec3::new(-(i as f32), j as f32, 0.0));
                n.push(Vec3::Z);
                if i > 0 {
                    p.push(Vec3::new(0.0, j as f32, i as f32));
                    n.push(Vec3::X);
                }
            }
        }
        let before = p.clone();
        let tree = KdTree::new(&p);
        let keep = vec![false; p.len()];
        let moved = reproject(&mut p, &mut n, &tree, &keep, 1.0, &Progress::hidden());
        assert!(moved <= 20, "only the edge line may move: {moved}");
        for (q, b) in p.iter().zip(&before) {
            let on_face = (q.z.abs() < 1e-5 && q.x <= 1e-5) || (q.x.abs() < 1e-5 && q.z >= -1e-5);
            assert!(on_face, "{b:?} went off the faces to {q:?}");
            assert!(q.distance(*b) <= MAX_OFFSET + 1e-5, "{b:?} -> {q:?}");
        }
    }

    #[test]
    fn a_kept_point_stays_even_off_the_surface() {
        let (mut p, mut n) = plane(12);
        p[50].z = 4.0;
        let at = p[50];
        let tree = KdTree::new(&p);
        let mut keep = vec![false; p.len()];
        keep[50] = true;
        assert_eq!(
            reproject(&mut p, &mut n, &tree, &keep, 1.0, &Progress::hidden()),
            0
        );
        assert_eq!(p[50], at);
    }
}
