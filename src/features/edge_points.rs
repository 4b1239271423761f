//! Edge points of the sheets method: a clone of each point near a crease goes to where its
//! face's surface meets the other face's, and is kept only where the input samples around that
//! spot fit the two faces, and around the stretch of crease it lies on too; clones are thinned
//! to one per small cube, and runs too short for an edge are dropped.

use glam::Vec3;
use rayon::prelude::*;

use crate::core::kernel::exp_neg;
use crate::core::progress::Progress;
use crate::core::spatial::{self, KdTree};
use crate::features::jet::Jet;
use crate::features::refit::Refit;
use crate::features::sheets::{self, Sheet, SheetScratch};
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

/// Clones within this, in δ, are a stretch of crease read together by the pooled test.
const POOL_RADIUS: f32 = 8.0;

/// The pooled test's tolerance, in δ: over a stretch the noise averages out, and a clean
/// fillet's samples sit inside by a few hundredths of δ even where each clone's test passed.
const POOL_TOLERANCE: f32 = 0.01;

/// Over a stretch, the samples may also sit inside by this share of the faces' residual
/// deviation: faces that fit their samples loosely (small faces under a 32δ jet) are offset by
/// that much at their edges as elsewhere, and it is not a rounding (docs/results.md).
const POOL_MISFIT: f32 = 0.5;

/// Edge points within this of each other, in δ, are one run. Kept clones are up to about 2δ
/// apart along an edge (a 2δ link split the val parts' edges into short runs).
const RUN_LINK: f32 = 3.0;

/// Runs spanning less than this, in δ, are dropped.
const MIN_RUN: f32 = 6.0;

/// Standard errors of the mean the test allows.
const TEST_Z: f32 = 2.0;

/// Clones are thinned to the first in each cube of this side, in δ: about four per δ of edge
/// before, and the coverage measured within 1δ barely moves (docs/results.md).
const SPACING: f32 = 0.5;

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

impl Crease {
    /// The point's own sheet and the other one.
    pub fn sheets(&self) -> (Sheet, Sheet) {
        (self.own, self.other)
    }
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

/// A clone where two faces meet, before the tests that keep it.
struct Candidate {
    wedge: Wedge,
    /// The own face's normal.
    normal: Vec3,
    /// Whether the input samples within `TEST_RADIUS` fit the wedge.
    fits: bool,
}

/// Edge points: position, normal (the point's own face's) and sharpness 1. For each point with
/// a crease, the nearest point where the two faces' surfaces meet (the refit faces where there
/// are, else the sheets' tangent planes), kept when it lies within `TRAVEL`, passes the
/// wedge test, and the stretch of crease within `POOL_RADIUS` passes it too.
pub fn place(v: &Inputs, crease_cos: f32, progress: &Progress) -> Vec<(Vec3, Vec3, f32)> {
    let c = v.smoothed;
    let delta = c.delta;
    // Only points at a crease place a clone; mapping over them alone keeps the candidates'
    // memory to their count.
    let at_crease: Vec<(usize, Crease)> = (0..c.positions.len())
        .filter_map(|i| Some((i, v.creases[i]?)))
        .collect();
    let found = progress.map_indexed(at_crease.len(), "place edges", |n| {
        let (i, k) = at_crease[n];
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
            let x = sheets::jet_crease(&own_face.0, &other_face.0, x0, crease_cos)?;
            if x.distance(p) > TRAVEL * delta {
                return None;
            }
            let wedge = Wedge::new(
                [own_face.0, other_face.0],
                own_face.1.max(other_face.1),
                k.sides,
                x,
            );
            let fits = wedge.test(v.input, nbrs).fits(delta, TEST_TOLERANCE, 0.0);
            Some(Candidate {
                wedge,
                normal: own.normal,
                fits,
            })
        })
    });
    let found: Vec<Candidate> = found.into_iter().flatten().collect();
    // Every stretch of crease is read once per cube, whether its clones fit or not: the pooled
    // test asks whether the stretch is sharp, and a fillet's clones that failed say it is not.
    let pool: Vec<&Wedge> =
        spatial::first_per_cube(found.iter().map(|k| k.wedge.x), SPACING * delta)
            .into_iter()
            .map(|k| &found[k].wedge)
            .collect();
    let pool_tree = KdTree::new(&pool.iter().map(|w| w.x).collect::<Vec<_>>());
    let fitting: Vec<&Candidate> = found.iter().filter(|k| k.fits).collect();
    let kept = spatial::first_per_cube(fitting.iter().map(|k| k.wedge.x), SPACING * delta);
    let placed: Vec<(Vec3, Vec3, f32)> = kept
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(near, nbrs), k| {
                let k = fitting[k];
                pool_tree.within_into(k.wedge.x, POOL_RADIUS * delta, near);
                pooled_test(v.input, k.wedge.x, &pool, near, nbrs)
                    .fits(delta, POOL_TOLERANCE, POOL_MISFIT)
                    .then_some((k.wedge.x, k.normal, 1.0))
            },
        )
        .flatten()
        .collect();
    long_runs(placed, delta)
}

/// The edge points whose run (points within `RUN_LINK` of each other) spans at least
/// `MIN_RUN` along some axis: a few clones on a fillet that passed their tests are a short
/// run, and a real edge is a long one.
fn long_runs(placed: Vec<(Vec3, Vec3, f32)>, delta: f32) -> Vec<(Vec3, Vec3, f32)> {
    let pos: Vec<Vec3> = placed.iter().map(|p| p.0).collect();
    let label = spatial::clusters(&pos, RUN_LINK * delta);
    let mut lo = vec![Vec3::INFINITY; pos.len()];
    let mut hi = vec![Vec3::NEG_INFINITY; pos.len()];
    for (&l, &p) in label.iter().zip(&pos) {
        lo[l as usize] = lo[l as usize].min(p);
        hi[l as usize] = hi[l as usize].max(p);
    }
    let min_run = MIN_RUN * delta;
    placed
        .into_iter()
        .zip(label)
        .filter(|(_, l)| (hi[*l as usize] - lo[*l as usize]).max_element() >= min_run)
        .map(|(p, _)| p)
        .collect()
}

/// The wedge test over a stretch of crease: each input sample within `TEST_RADIUS` of one of
/// the clones `pool[near]` (those within `POOL_RADIUS` of `x`) is read once, against the
/// nearest of them.
fn pooled_test(input: &Cloud, x: Vec3, pool: &[&Wedge], near: &[u32], nbrs: &mut Vec<u32>) -> Stat {
    let radius = TEST_RADIUS * input.delta;
    input
        .tree
        .within_into(x, POOL_RADIUS * input.delta + radius, nbrs);
    let mut acc = Stat::default();
    for &j in nbrs.iter() {
        let q = input.positions[j as usize];
        let nearest = near
            .iter()
            .map(|&w| (pool[w as usize].x.distance_squared(q), w))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((d2, w)) = nearest.filter(|(d2, _)| *d2 <= radius * radius) {
            acc.add(pool[w as usize].height(q), d2, radius);
        }
    }
    // The faces' noise: the mean of the clones' known deviations.
    let (sum, n) = near
        .iter()
        .map(|&w| pool[w as usize].deviation)
        .filter(|d| d.is_finite())
        .fold((0.0, 0u32), |(s, n), d| (s + d, n + 1));
    acc.finish((n > 0).then(|| sum / n as f32))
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
/// Two faces meeting at a crease point, each kept on its side of the other.
struct Wedge {
    faces: [Jet; 2],
    /// The larger of the faces' residual deviations (input units); NaN when neither is known.
    deviation: f32,
    /// The crease point.
    x: Vec3,
    /// A sample whose offset from `x` has a positive dot with this lies in face 0's half.
    split: Vec3,
    /// `into[k]`: the side (±1) of face k that is inside the wedge.
    into: [f32; 2],
}

impl Wedge {
    /// The wedge at crease point `x` of `faces`; `sides[k]` is the side (±1) of the other
    /// face's surface that face k lies on.
    fn new(faces: [Jet; 2], deviation: f32, sides: [f32; 2], x: Vec3) -> Self {
        let ((_, na), (_, nb)) = (faces[0].under(x), faces[1].under(x));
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
        Wedge {
            faces,
            deviation,
            x,
            split: half(na, nb, sides[0]) - half(nb, na, sides[1]),
            // Into the wedge is the side of one face that the other face lies on.
            into: [sides[1], sides[0]],
        }
    }

    /// How far sample `q` sits inside the wedge, read against the face whose half it lies in.
    fn height(&self, q: Vec3) -> f32 {
        let k = usize::from(self.split.dot(q - self.x) < 0.0);
        self.into[k] * self.faces[k].residual(q)
    }

    /// The wedge test's statistics over the input samples within `TEST_RADIUS` of the crease
    /// point, Gaussian-weighted by their distance to it.
    fn test(&self, input: &Cloud, nbrs: &mut Vec<u32>) -> Stat {
        let radius = TEST_RADIUS * input.delta;
        input.tree.within_into(self.x, radius, nbrs);
        let mut acc = Stat::default();
        for &j in nbrs.iter() {
            let q = input.positions[j as usize];
            acc.add(self.height(q), (q - self.x).length_squared(), radius);
        }
        acc.finish(self.deviation.is_finite().then_some(self.deviation))
    }
}

/// Weighted moments of the samples' heights into a wedge, and what the test compares.
#[derive(Debug, Default, Clone, Copy)]
struct Stat {
    sw: f32,
    sw2: f32,
    sh: f32,
    shh: f32,
    /// The faces' noise (input units), once finished.
    deviation: f32,
}

impl Stat {
    /// Adds a sample of height `h` at squared distance `d2` from its crease point; the weight
    /// is a Gaussian of σ = `radius` / 2.
    fn add(&mut self, h: f32, d2: f32, radius: f32) {
        let w = exp_neg(-d2 / (2.0 * (radius / 2.0).powi(2)));
        self.sw += w;
        self.sw2 += w * w;
        self.sh += w * h;
        self.shh += w * h * h;
    }

    /// Sets the faces' noise: `deviation` where known, else the samples' own spread (two
    /// planes given without a refit have no deviation of their own).
    fn finish(mut self, deviation: Option<f32>) -> Stat {
        let mean = self.sh / self.sw.max(f32::MIN_POSITIVE);
        self.deviation = deviation.unwrap_or_else(|| {
            (self.shh / self.sw.max(f32::MIN_POSITIVE) - mean * mean)
                .max(0.0)
                .sqrt()
        });
        self
    }

    /// Whether the weighted mean height stays within `tolerance` δ plus `TEST_Z` standard
    /// errors of the faces' noise plus `misfit` times that noise; true with no samples.
    fn fits(&self, delta: f32, tolerance: f32, misfit: f32) -> bool {
        if self.sw <= 0.0 {
            return true;
        }
        let mean = self.sh / self.sw;
        let n_eff = self.sw * self.sw / self.sw2.max(f32::MIN_POSITIVE);
        mean <= tolerance * delta + (TEST_Z / n_eff.sqrt() + misfit) * self.deviation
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

    /// Of 200 stations along the middle of the edge (x = z = 0, |y| ≤ 0.8), how many have an
    /// edge point within 1δ; and 200.
    fn covered(pts: &[Vec3], d: f32) -> (usize, usize) {
        let steps = 200;
        let covered = (0..steps)
            .filter(|&k| {
                let y = -0.8 + 1.6 * k as f32 / steps as f32;
                pts.iter().any(|p| p.distance(Vec3::new(0.0, y, 0.0)) < d)
            })
            .count();
        (covered, steps)
    }

    #[test]
    fn a_sharp_edge_gets_points_on_it_along_its_length() {
        let (pos, nrm) = edge(0.0);
        let (pts, d) = edge_points_of(&pos, &nrm);
        // Off the line x = z = 0, and how much of the middle of the edge has a point within 1δ.
        let off: Vec<f32> = pts.iter().map(|p| p.x.hypot(p.z) / d).collect();
        let mean = off.iter().sum::<f32>() / off.len().max(1) as f32;
        let max = off.iter().copied().fold(0.0, f32::max);
        let (covered, steps) = covered(&pts, d);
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
    fn regression_a_45_degree_edge_gets_edge_points() {
        // The plane z = 0 (x < 0) and a face falling from it at 45°, 14,000 area samples with
        // exact normals. Before modes stopped sharing neighbours (sheets.rs) it got none;
        // measured: 257 points, at most 0.04δ off the edge, 188 of 200 stations covered.
        let t = std::f32::consts::FRAC_PI_4;
        let (down, nb) = (
            Vec3::new(t.cos(), 0.0, -t.sin()),
            Vec3::new(t.sin(), 0.0, t.cos()),
        );
        let (sharp, _) = edge(0.0);
        let (pos, nrm): (Vec<Vec3>, Vec<Vec3>) = sharp
            .iter()
            .map(|p| {
                if p.z == 0.0 {
                    (*p, Vec3::Z)
                } else {
                    (down * -p.z + Vec3::new(0.0, p.y, 0.0), nb)
                }
            })
            .unzip();
        let (pts, d) = edge_points_of(&pos, &nrm);
        let off = pts.iter().map(|p| p.x.hypot(p.z) / d).fold(0.0, f32::max);
        let (covered, steps) = covered(&pts, d);
        eprintln!(
            "{} edge points, {off}δ max off, {covered}/{steps}",
            pts.len()
        );
        assert!(off < 0.5, "{off}δ max off the edge");
        assert!(
            covered as f32 > 0.6 * steps as f32,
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

    #[test]
    fn regression_a_small_clean_fillet_whose_clones_each_pass_is_dropped_as_a_stretch() {
        // A fillet of radius 1.5δ: its faces' planes meet 0.6δ off the arc, and its samples
        // sit inside the wedge by a few hundredths of δ per clone, under each clone's
        // tolerance. Read over the stretch, they fail.
        let (sharp, _) = edge(0.0);
        let d = delta(&sharp, &KdTree::new(&sharp));
        let (pos, nrm) = edge(1.5 * d);
        let (pts, _) = edge_points_of(&pos, &nrm);
        eprintln!("{} edge points on the 1.5δ fillet", pts.len());
        assert!(pts.len() < 10, "{} edge points on a 1.5δ fillet", pts.len());
    }

    #[test]
    fn a_short_run_of_edge_points_is_dropped_and_a_long_one_kept() {
        let d = 0.1;
        let mut placed: Vec<(Vec3, Vec3, f32)> = (0..40)
            .map(|k| (Vec3::new(k as f32 * 0.5 * d, 0.0, 0.0), Vec3::Z, 1.0))
            .collect();
        // 5δ long, and 10δ away from the long run.
        placed.extend((0..11).map(|k| (Vec3::new(k as f32 * 0.5 * d, 1.0, 0.0), Vec3::Z, 1.0)));
        let kept = long_runs(placed, d);
        assert_eq!(kept.len(), 40);
        assert!(kept.iter().all(|p| p.0.y == 0.0));
    }
}
