//! The sharpness field near creases, from geometry. Where the network puts an edge near a
//! point, the two faces of its neighbourhood (its sheets, each refit on the neighbours whose
//! normals lie within `FACE_COS` of it) meet on a line; the point's distance d to that line
//! gives s = max(0, 1 − d/4δ). The network tells edges from fillets and noise, and the planes
//! place the edge to a fraction of δ, where the network's own estimate of d spreads by about
//! a δ (docs/results.md, "Crease distance").

use glam::Vec3;

use crate::core::progress::Progress;
use crate::features::edge_points;
use crate::features::sheets::{self, Sheet, SheetScratch};
use crate::local::representation::Cloud;

/// Field value at or above which a point's s is recomputed from its crease.
pub const DEFAULT_GATE: f32 = 0.3;
/// Radius of the neighbourhood the faces are fitted in, in δ (about 110 points on a face).
pub const RADIUS: f32 = 12.0;
/// Faces meeting at more than 30° (this cosine) make a crease, as the ground truth counts.
const CREASE_COS: f32 = 0.866;
/// A neighbour belongs to a face when its normal lies within 12° of the face's (this cosine):
/// PCA normals blend across an edge, and the blended ones would tilt the face toward it.
const FACE_COS: f32 = 0.978;
/// Fewest neighbours a refit face needs.
const MIN_FACE_POINTS: usize = 6;
/// The wedge test reads the samples within this distance of the crease point, in δ.
const WEDGE_RADIUS: f32 = 2.0;
/// Largest mean distance of those samples to the nearer face beyond the faces' own samples'
/// mean distance to theirs (the noise), in δ: a fillet's samples stand off both faces near the
/// virtual crease, a sharp edge's do not.
const WEDGE_TOLERANCE: f32 = 0.1;

/// A neighbour belongs to a face when it lies within this distance of the sheet's plane, in δ.
const FACE_BAND: f32 = 1.0;

/// Whether a sample at `q` with normal `nq` belongs to the face through `at` with normal `n`:
/// its normal within `FACE_COS` of the face's, and within `FACE_BAND`·δ of its plane (a parallel
/// face nearby, the other level of a step, is another face).
fn on_face(q: Vec3, nq: Vec3, at: Vec3, n: Vec3, delta: f32) -> bool {
    nq.dot(n) > FACE_COS && n.dot(q - at).abs() < FACE_BAND * delta
}

/// A face refit on the neighbours (in `nbrs`) [`on_face`] of the sheet: the foot of `p` on
/// their plane, and its normal.
fn face(c: &Cloud, nbrs: &[u32], p: Vec3, sheet: &Sheet) -> Option<(Vec3, Vec3)> {
    let (n, at, delta) = (sheet.normal, sheet.foot, c.delta);
    let (positions, normals) = (c.positions, c.normals);
    let items = nbrs
        .iter()
        .map(move |&j| (positions[j as usize], normals[j as usize]))
        .filter(move |&(q, nq)| on_face(q, nq, at, n, delta))
        .map(|(q, nq)| (q, nq, 1.0));
    // The plane of the face's positions: the normals of the points nearest the edge are
    // blended, and their mean would tilt it.
    (items.clone().count() >= MIN_FACE_POINTS).then(|| sheets::pca_plane(p, n, items))
}

/// The distance from point `i` to the crease of its two faces, in input units; `None` when
/// it has no crease or its samples do not fit a wedge there.
fn distance(c: &Cloud, i: usize, s: &mut SheetScratch) -> Option<f32> {
    let p = c.positions[i];
    sheets::fit(c, p, RADIUS * c.delta, false, s);
    let (a, b) = edge_points::crease_of(s, p, c.delta, CREASE_COS)?.sheets();
    let nbrs = s.neighbours();
    let (fa, na) = face(c, nbrs, p, &a)?;
    let (fb, nb) = face(c, nbrs, p, &b)?;
    let x = sheets::plane_crease(fa, na, fb, nb, p, CREASE_COS)?;
    // The wedge test: the samples near the crease lie as close to the nearer face as the
    // faces' own samples lie to theirs (their noise), within `WEDGE_TOLERANCE`.
    let (mut near, mut n_near, mut own, mut n_own) = (0.0f32, 0usize, 0.0f32, 0usize);
    for &j in nbrs {
        let (q, nq) = (c.positions[j as usize], c.normals[j as usize]);
        let (da, db) = (na.dot(q - fa).abs(), nb.dot(q - fb).abs());
        if q.distance(x) < WEDGE_RADIUS * c.delta {
            near += da.min(db);
            n_near += 1;
        } else if on_face(q, nq, fa, na, c.delta) || on_face(q, nq, fb, nb, c.delta) {
            own += da.min(db);
            n_own += 1;
        }
    }
    let noise = own / n_own.max(1) as f32;
    let fits = n_near == 0 || near / (n_near as f32) < noise + WEDGE_TOLERANCE * c.delta;
    fits.then(|| x.distance(p))
}

/// `field` (one value per point of `c`) with every value at or above `gate` replaced by
/// max(0, 1 − d/4δ), d the point's distance to the crease of its two faces; values below the
/// gate, and points without a crease that fits, keep the network's value.
pub fn refine(c: &Cloud, field: &[f32], gate: f32, progress: &Progress) -> Vec<f32> {
    let four_delta = 4.0 * c.delta;
    progress.map_indexed(field.len(), "crease distance", |i| {
        thread_local!(static S: std::cell::RefCell<SheetScratch> = std::cell::RefCell::new(SheetScratch::default()));
        let v = field[i];
        if v < gate {
            return v;
        }
        S.with(|s| {
            distance(c, i, &mut s.borrow_mut()).map_or(v, |d| (1.0 - d / four_delta).max(0.0))
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::normals;
    use crate::core::spatial::{delta, KdTree};

    /// Samples of the 90° ridge z = 0 (x < 0) ∪ x = 0 (z < 0) on a jittered grid of spacing h,
    /// with a fillet of radius `fillet` (0: none) in place of the edge.
    fn ridge(h: f32, fillet: f32) -> Vec<Vec3> {
        let jitter = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        let mut p = Vec::new();
        let n = (1.0 / h) as i32;
        for j in -n..=n {
            for i in 0..2 * n {
                // Arc length t along the profile from the top face (x < 0) down the side.
                let t = -1.0 + (i as f32 + 0.5 + 0.3 * jitter(i, j)) * h;
                let y = (j as f32 + 0.3 * jitter(j, i)) * h;
                let arc = std::f32::consts::FRAC_PI_2 * fillet;
                let q = if t < -fillet {
                    Vec3::new(t, y, 0.0)
                } else if t > -fillet + arc {
                    Vec3::new(0.0, y, -(t - (-fillet + arc)) - fillet)
                } else {
                    let a = (t + fillet) / fillet.max(1e-9);
                    Vec3::new(-fillet + fillet * a.sin(), y, -fillet + fillet * a.cos())
                };
                p.push(q);
            }
        }
        p
    }

    /// The refined field on `pos` from a field of 0.5 everywhere, with its δ.
    fn refined(pos: &[Vec3]) -> (Vec<f32>, f32) {
        let tree = KdTree::new(pos);
        let nrm = normals::compute(pos, &tree, normals::DEFAULT_K, &Progress::hidden());
        let d = delta(pos, &tree);
        let c = Cloud {
            positions: pos,
            normals: &nrm,
            tree: &tree,
            delta: d,
        };
        (
            refine(&c, &vec![0.5; pos.len()], DEFAULT_GATE, &Progress::hidden()),
            d,
        )
    }

    #[test]
    fn near_a_sharp_ridge_the_field_is_the_distance_to_it() {
        let pos = ridge(0.02, 0.0);
        let (s, d) = refined(&pos);
        // Points within 3δ of the edge line (x = z = 0), away from the open borders.
        let (mut err, mut n) = (0.0f32, 0);
        for (q, v) in pos.iter().zip(&s) {
            let dist = (q.x * q.x + q.z * q.z).sqrt();
            if dist < 3.0 * d && q.y.abs() < 0.6 {
                let truth = 1.0 - dist / (4.0 * d);
                err += (v - truth).abs();
                n += 1;
            }
        }
        let mean = err / n as f32;
        assert!(n > 100, "{n}");
        // 0.05 is a fifth of δ in distance.
        assert!(mean < 0.05, "mean |s − truth| {mean} over {n} points");
    }

    #[test]
    fn on_a_plane_and_on_a_fillet_the_field_is_left_to_the_network() {
        let mesh_plane: Vec<Vec3> = ridge(0.02, 0.0)
            .into_iter()
            .filter(|q| q.z == 0.0)
            .collect();
        let (s, _) = refined(&mesh_plane);
        assert!(s.iter().all(|&v| v == 0.5), "a plane has no crease");
        // A fillet of radius about 2δ: the faces' planes meet on a virtual crease, but the
        // samples there stand off both, so the network's value stays.
        let pos = ridge(0.02, 0.04);
        let (s, d) = refined(&pos);
        assert!(
            0.04 / d > 1.5 && 0.04 / d < 3.0,
            "fillet radius {} δ",
            0.04 / d
        );
        let moved = s.iter().filter(|&&v| v != 0.5).count();
        assert!(
            (moved as f32) < 0.02 * s.len() as f32,
            "{moved} of {} points took a crease on a fillet",
            s.len()
        );
    }
}
