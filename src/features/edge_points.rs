//! Edge points of the sheets method: a clone of each point near a crease goes to where its
//! face's surface meets the other face's, and is kept only where the input samples around that
//! spot fit the two faces; clones are then thinned to one per small cube.

use glam::Vec3;

use crate::core::kernel::exp_neg;
use crate::core::progress::Progress;
use crate::core::spatial;
use crate::features::refit::Refit;
use crate::features::sheets::{self, Jet, Sheet, SheetScratch};
use crate::local::representation::Cloud;

/// A point this close to a second sheet, in δ, places a clone on their crease. Points are about
/// 2δ apart (δ is the mean nearest-neighbour distance), so at 1.5δ stretches of an edge had no
/// point near enough: on the val split, 1.5δ / 3δ / 4δ / 6δ covered 68% / 86% / 90% / 90% of
/// the clean curves' length (docs/results.md).
const BAND: f32 = 4.0;

/// Farthest a clone may travel from its point, in δ.
const TRAVEL: f32 = 4.0;

/// A refit point's face stands for the other face when the point lies this close to the
/// crease point, in δ, and its normal is within 25° of the other sheet's.
const OTHER_FACE_RADIUS: f32 = 1.5;

/// ... the cosine of that 25°.
const OTHER_FACE_COS: f32 = 0.906;

/// Input samples within this of the crease point, in δ, test it.
const TEST_RADIUS: f32 = 2.5;

/// The input samples around a crease point may sit inside the wedge of the two faces by this
/// much on average, in δ, plus `TEST_Z` standard errors of the faces' noise: more, and they
/// round the corner off (a fillet, whose tangent planes meet off the surface).
const TEST_TOLERANCE: f32 = 0.05;

/// Standard errors of the mean the test allows.
const TEST_Z: f32 = 2.0;

/// Clones are thinned to the first in each cube of this side, in δ: about four per δ of edge
/// before, and the coverage measured within 1δ barely moves (docs/results.md).
const SPACING: f32 = 0.5;

/// Steps of the alternating projection onto two faces' surfaces.
const CREASE_STEPS: usize = 4;

/// A point's two sheets at a crease, from a sheets pass: its own (the nearest) and the nearest
/// other within `BAND` that meets it at a crease, with the side each lies on of the other.
#[derive(Debug, Clone, Copy)]
pub struct Crease {
    own: Sheet,
    other: Sheet,
    /// `sides[0]`: the side (±1) of the other sheet that the own sheet's points lie on;
    /// `sides[1]` the converse.
    sides: [f32; 2],
}

/// The crease of the sheets `s` fitted at `p` (δ in input units): `None` unless a second sheet
/// within `BAND` meets the nearest at more than `acos(crease_cos)`.
pub fn crease_of(s: &SheetScratch, p: Vec3, delta: f32, crease_cos: f32) -> Option<Crease> {
    let a = sheets::nearest(&s.sheets, p)?;
    let own = s.sheets[a];
    let mut best: Option<(usize, f32)> = None;
    for (b, other) in s.sheets.iter().enumerate() {
        let d = other.foot.distance(p);
        if b != a
            && d < BAND * delta
            && own.normal.dot(other.normal) < crease_cos
            && best.is_none_or(|(_, bd)| d < bd)
        {
            best = Some((b, d));
        }
    }
    let (b, _) = best?;
    Some(Crease {
        own,
        other: s.sheets[b],
        sides: [s.side[a][b], s.side[b][a]],
    })
}

/// What edge placement reads: the smoothed cloud, the input it came from, each point's crease
/// in the last sheets pass and its refit.
pub struct Inputs<'a> {
    /// The smoothed cloud.
    pub smoothed: &'a Cloud<'a>,
    /// The input cloud, in the same order.
    pub input: &'a Cloud<'a>,
    /// Each point's crease in the last sheets pass.
    pub creases: &'a [Option<Crease>],
    /// Each point's refit in the last refit round.
    pub faces: &'a [Option<Refit>],
}

/// Edge points: position, normal (the point's own face's) and sharpness 1. For each point with
/// a crease, the nearest point where the two faces' surfaces meet (the refit faces where there
/// are, else the sheets' tangent planes), kept when it lies within `TRAVEL` and passes the
/// wedge test.
pub fn place(v: &Inputs, crease_cos: f32, progress: &Progress) -> Vec<(Vec3, Vec3, f32)> {
    let c = v.smoothed;
    let delta = c.delta;
    let out = progress.map_indexed(c.positions.len(), "place edges", |i| {
        let k = v.creases[i]?;
        thread_local!(static S: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) });
        S.with(|nbrs| {
            let nbrs = &mut *nbrs.borrow_mut();
            let p = c.positions[i];
            let (own, other) = (k.own, k.other);
            let x0 = sheets::crease_point(&own, &other, p, crease_cos)?;
            // A face that was not refit is its sheet's tangent plane, of unknown deviation.
            let own_face = v.faces[i].map_or((Jet::plane(own.foot, own.normal), f32::NAN), |r| {
                (r.face, r.deviation)
            });
            let other_face = other_face(v, x0, other.normal, nbrs)
                .unwrap_or((Jet::plane(other.foot, other.normal), f32::NAN));
            let x = crease(&own_face.0, &other_face.0, x0, crease_cos)?;
            let wedge = Wedge {
                faces: [own_face.0, other_face.0],
                deviation: own_face.1.max(other_face.1),
                sides: k.sides,
            };
            (x.distance(p) <= TRAVEL * delta && wedge.fits(v.input, x, nbrs))
                .then_some((x, own.normal, 1.0))
        })
    });
    let placed: Vec<(Vec3, Vec3, f32)> = out.into_iter().flatten().collect();
    spatial::first_per_cube(placed.iter().map(|p| p.0), SPACING * delta)
        .into_iter()
        .map(|k| placed[k])
        .collect()
}

/// The face and deviation of the refit point nearest to `x` within `OTHER_FACE_RADIUS` whose
/// normal is within 25° of `normal`.
fn other_face(v: &Inputs, x: Vec3, normal: Vec3, nbrs: &mut Vec<u32>) -> Option<(Jet, f32)> {
    let c = v.smoothed;
    c.tree.within_into(x, OTHER_FACE_RADIUS * c.delta, nbrs);
    nbrs.iter()
        .map(|&j| j as usize)
        .filter(|&j| c.normals[j].dot(normal) > OTHER_FACE_COS)
        .filter_map(|j| v.faces[j].map(|r| (c.positions[j].distance_squared(x), r)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, r)| (r.face, r.deviation))
}

/// The point nearest to `p` where the surfaces of faces `a` and `b` meet, found from their
/// tangent planes by alternating projection; `None` when the planes are within `min_angle_cos`
/// of parallel on the way.
fn crease(a: &Jet, b: &Jet, p: Vec3, min_angle_cos: f32) -> Option<Vec3> {
    let mut x = p;
    for _ in 0..CREASE_STEPS {
        let ((fa, na), (fb, nb)) = (a.under(x), b.under(x));
        x = sheets::plane_crease(fa, na, fb, nb, x, min_angle_cos)?;
    }
    x.is_finite().then_some(x)
}

/// Two faces meeting at a crease, each kept on its side of the other.
struct Wedge {
    faces: [Jet; 2],
    /// The larger of the faces' residual deviations (input units); NaN when neither is known.
    deviation: f32,
    /// `sides[k]`: the side (±1) of the other face's surface that face k lies on.
    sides: [f32; 2],
}

impl Wedge {
    /// Whether the input samples within `TEST_RADIUS` of the crease point `x` sit on the two
    /// faces: each sample is read against the face whose half it lies in, its height measured
    /// into the wedge, and the Gaussian-weighted mean height must stay within
    /// `TEST_TOLERANCE` + `TEST_Z` standard errors of the faces' own residual deviation.
    fn fits(&self, input: &Cloud, x: Vec3, nbrs: &mut Vec<u32>) -> bool {
        let delta = input.delta;
        let [fa, fb] = &self.faces;
        let ((_, na), (_, nb)) = (fa.under(x), fb.under(x));
        let e = na.cross(nb).normalize_or_zero();
        // Each face's half runs from the crease along its surface away from the other face's
        // surface, on the side the face's points lie on.
        let half = |n: Vec3, other_n: Vec3, side: f32| {
            let t = e.cross(n);
            if other_n.dot(t) * side < 0.0 {
                -t
            } else {
                t
            }
        };
        let split = half(na, nb, self.sides[0]) - half(nb, na, self.sides[1]);
        // Into the wedge is the side of one face that the other face lies on.
        let (into_a, into_b) = (self.sides[1], self.sides[0]);
        let radius = TEST_RADIUS * delta;
        input.tree.within_into(x, radius, nbrs);
        let inv = 1.0 / (2.0 * (radius / 2.0).powi(2));
        let (mut sw, mut sw2, mut sh, mut shh) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for &j in nbrs.iter() {
            let q = input.positions[j as usize];
            let h = if split.dot(q - x) >= 0.0 {
                into_a * fa.residual(q)
            } else {
                into_b * fb.residual(q)
            };
            let w = exp_neg(-(q - x).length_squared() * inv);
            sw += w;
            sw2 += w * w;
            sh += w * h;
            shh += w * h * h;
        }
        if sw <= 0.0 {
            return true;
        }
        let mean = sh / sw;
        // Two planes given (no refit) have no deviation of their own: the samples' spread.
        let deviation = if self.deviation.is_finite() {
            self.deviation
        } else {
            (shh / sw - mean * mean).max(0.0).sqrt()
        };
        let n_eff = sw * sw / sw2.max(f32::MIN_POSITIVE);
        mean <= TEST_TOLERANCE * delta + TEST_Z * deviation / n_eff.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::spatial::{delta, KdTree};
    use crate::features::field::Field;
    use crate::features::smooth::{self, Params};

    /// A convex 90° edge along y, the faces z = 0 (x < 0) and x = 0 (z < 0), rounded by a
    /// fillet of `radius` (0: sharp), sampled at random by area, 14,000 points with exact
    /// normals.
    fn edge(radius: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let (len, width) = (2.0f32, 1.0f32);
        let arc = std::f32::consts::FRAC_PI_2 * radius;
        let profile = 2.0 * (width - radius) + arc;
        let mut seed = 12345u64;
        let mut unit = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for _ in 0..14_000 {
            let (s, y) = (unit() * profile, unit() * len - len / 2.0);
            let (p, n) = if s < width - radius {
                (Vec3::new(-width + s, y, 0.0), Vec3::Z)
            } else if s < width - radius + arc {
                let t = (s - (width - radius)) / radius.max(f32::MIN_POSITIVE);
                let n = Vec3::new(t.sin(), 0.0, t.cos());
                (Vec3::new(-radius, y, -radius) + radius * n, n)
            } else {
                let u = s - (width - radius) - arc;
                (Vec3::new(0.0, y, -radius - u), Vec3::X)
            };
            pos.push(p);
            nrm.push(n);
        }
        (pos, nrm)
    }

    /// The edge points of the default smoothing, and δ.
    fn edge_points_of(pos: &[Vec3], nrm: &[Vec3]) -> (Vec<Vec3>, f32) {
        let tree = KdTree::new(pos);
        let d = delta(pos, &tree);
        let f = Field::new(pos, nrm, &[], &tree, d);
        let out = smooth::smooth(&f, &Params::default(), None, &Progress::hidden());
        (out.edge_positions, d)
    }

    #[test]
    fn a_sharp_edge_gets_points_on_it_along_its_length() {
        let (pos, nrm) = edge(0.0);
        let (pts, d) = edge_points_of(&pos, &nrm);
        // Off the line x = z = 0, and how much of the middle of the edge has a point within 1δ.
        let off: Vec<f32> = pts.iter().map(|p| p.x.hypot(p.z) / d).collect();
        let mean = off.iter().sum::<f32>() / off.len().max(1) as f32;
        let max = off.iter().copied().fold(0.0, f32::max);
        let steps = 200;
        let covered = (0..steps)
            .filter(|&k| {
                let y = -0.8 + 1.6 * k as f32 / steps as f32;
                pts.iter().any(|p| p.distance(Vec3::new(0.0, y, 0.0)) < d)
            })
            .count();
        eprintln!(
            "{} edge points, {mean}δ / {max}δ off, {covered}/{steps}",
            pts.len()
        );
        assert!(
            mean < 0.1 && max < 0.5,
            "{mean}δ mean, {max}δ max off the edge"
        );
        assert!(
            covered as f32 > 0.95 * steps as f32,
            "{covered}/{steps} covered"
        );
    }

    #[test]
    fn regression_a_rounded_edge_gets_few_points_off_its_surface() {
        // A fillet of radius 3δ, whose faces' planes meet 1.2δ off its arc. Measured: 48 edge
        // points against 354 on the sharp edge; 255 without the wedge test, 84 with the faces'
        // untrimmed deviation.
        let (sharp, nrm) = edge(0.0);
        let d = delta(&sharp, &KdTree::new(&sharp));
        let sharp = edge_points_of(&sharp, &nrm).0.len();
        let (pos, nrm) = edge(3.0 * d);
        let (pts, _) = edge_points_of(&pos, &nrm);
        eprintln!(
            "{} edge points on the fillet, {sharp} on the sharp edge",
            pts.len()
        );
        assert!(
            (pts.len() as f32) < 0.2 * sharp as f32,
            "{} edge points on a fillet ({sharp} on the sharp edge)",
            pts.len()
        );
    }
}
