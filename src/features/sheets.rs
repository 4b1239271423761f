//! One-sided surfaces ("sheets") of a neighbourhood, found from the modes of its normals: near
//! a sharp edge the neighbours' normals cluster around each face's normal, so a fit per mode
//! sees one face only. A point is moved onto the nearest sheet, and where two sheets meet at
//! an angle a point is placed on their intersection. Needs no sharpness field.

use glam::{Vec2, Vec3};

use crate::core::kernel::exp_neg;
use crate::core::lanes;
use crate::core::spatial::BlockScratch;
use crate::features::jet::{self, Jet};
use crate::local::representation::Cloud;

/// Most sheets per neighbourhood: three faces meet at a box corner, and one of them may come
/// in two layers.
pub const MAX_SHEETS: usize = 4;

/// Most normal modes per neighbourhood (three faces at a box corner).
const MAX_MODES: usize = 3;

/// Angular bandwidth of the normal modes, radians (15°): wide enough for PCA normals of a
/// noisy face, narrow enough that the faces of a 30° edge are two modes.
const BANDWIDTH: f32 = 0.26;

/// Modes closer than this (cosine of 25°) are one sheet.
const SAME_MODE_COS: f32 = 0.906;

/// A neighbourhood whose normals all lie within this (cosine of 12.5°, half of 25°) of their
/// mean has one mode. After the first pass most of a part's points have such a neighbourhood
/// (56–63% on the 100,000-point fandisk cloud), and the density of every candidate was most of
/// the mode search's time.
const NARROW_COS: f32 = 0.976;

/// Modes further apart than this (cosine of 40°) do not share neighbours: each neighbour
/// counts for the one its normal is nearest.
const DISTINCT_MODES_COS: f32 = 0.766;

/// A candidate mode needs at least this share of the neighbourhood's spatial weight.
const MIN_SHARE: f32 = 0.03;

/// A candidate mode also needs the spatial weight of this many points at the query point: in
/// the sparse neighbourhood of an outlier, 3% is a point or two, and a sheet through them
/// would hold the outlier where it is.
const MIN_MODE_WEIGHT: f32 = 4.0;

/// Two layers of one mode's points must lie this many within-layer deviations apart: one
/// noisy face, even a uniform spread of heights, splits at under 3.5.
const LAYER_GAP: f32 = 4.0;

/// Each layer needs this share of its mode's weight: after a pass has pulled a face tight, a few
/// stragglers off it would otherwise be a layer far apart from it, and be held there.
const LAYER_MIN_SHARE: f32 = 0.1;

/// Bins of the height histogram a mode's layers are split on, over ±radius (a third of δ at
/// 8δ).
const LAYER_BINS: usize = 48;

/// Candidate normals tried as mean-shift starts, at most.
const CANDIDATES: usize = 32;

/// Neighbours the density of each candidate is estimated over, at most.
const DENSITY_SAMPLES: usize = 64;

/// Mean-shift steps per mode.
const SHIFT_STEPS: usize = 4;

/// One sheet: the projection of the query point onto a surface fitted to one normal mode.
#[derive(Debug, Clone, Copy)]
pub struct Sheet {
    /// The query point projected onto the sheet.
    pub foot: Vec3,
    /// The sheet's unit normal at `foot`.
    pub normal: Vec3,
    /// The mode of the neighbours' normals it was fitted to.
    pub mode: Vec3,
}

/// Per-thread buffers.
#[derive(Default)]
pub struct SheetScratch {
    nbrs: Vec<u32>,
    block: BlockScratch,
    /// The neighbours' positions and normals, gathered once per query: every loop below reads
    /// them several times.
    pos: Vec<Vec3>,
    nrm: Vec<Vec3>,
    ws: Vec<f32>,
    /// All the neighbours' normals and weights, and every `DENSITY_SAMPLES`-th: the kernel loops
    /// read them as coordinate arrays, which vectorise.
    all: Normals,
    sub: Normals,
    /// One kernel value per neighbour, summed in order afterwards.
    kernel: Vec<f32>,
    /// Mean-shift starts with their estimated density.
    density: Vec<(f32, Vec3)>,
    /// Per sheet, each neighbour's spatial weight times its normal's agreement with the mode
    /// (and zero off the sheet's layer).
    sheet_ws: [Vec<f32>; MAX_SHEETS],
    /// The sheets of the last query.
    pub sheets: Vec<Sheet>,

    /// `side[a][b]`: the side (±1) of sheet b's tangent plane that sheet a's own points lie on.
    pub side: [[f32; MAX_SHEETS]; MAX_SHEETS],
    /// Whether a lone mode between two clusters of normals is split into them ([`split_blend`]);
    /// off for the smoothing passes.
    pub split_blend: bool,
}

/// Angular kernel of the modes: exp(−(1 − cos θ)/β²) ≈ exp(−θ²/(2β²)).
#[inline]
fn angular(cos: f32) -> f32 {
    exp_neg(-(1.0 - cos) / (BANDWIDTH * BANDWIDTH))
}

/// Unit normals as coordinate arrays, with a weight each.
#[derive(Default)]
struct Normals {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    w: Vec<f32>,
}

impl Normals {
    /// Every `step`-th of `nrm` and its weight in `ws`.
    fn fill(&mut self, nrm: &[Vec3], ws: &[f32], step: usize) {
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.w] {
            v.clear();
        }
        self.x.extend(nrm.iter().step_by(step).map(|n| n.x));
        self.y.extend(nrm.iter().step_by(step).map(|n| n.y));
        self.z.extend(nrm.iter().step_by(step).map(|n| n.z));
        self.w.extend(ws.iter().step_by(step));
    }

    /// The weighted mean direction of the normals.
    fn mean(&self) -> Vec3 {
        Vec3::new(
            lanes::dot(&self.w, &self.x),
            lanes::dot(&self.w, &self.y),
            lanes::dot(&self.w, &self.z),
        )
        .normalize_or(Vec3::Z)
    }

    /// Whether every normal of positive weight is within `cos` of `m`.
    fn within_cone(&self, m: Vec3, cos: f32) -> bool {
        let mut lowest = f32::INFINITY;
        for (((&x, &y), &z), &w) in self.x.iter().zip(&self.y).zip(&self.z).zip(&self.w) {
            let c = if w > 0.0 {
                m.x * x + m.y * y + m.z * z
            } else {
                1.0
            };
            lowest = lowest.min(c);
        }
        lowest >= cos
    }

    /// Each normal's weight times its angular kernel to `m`, into `out`: the same values as
    /// `w * angular(m.dot(n))`, in a loop that vectorises (a sheets pass of 100,000 points went
    /// from 1.3 s to 0.95 s).
    fn kernel(&self, m: Vec3, out: &mut Vec<f32>) {
        out.clear();
        out.extend(
            self.x
                .iter()
                .zip(&self.y)
                .zip(&self.z)
                .zip(&self.w)
                .map(|(((&x, &y), &z), &w)| w * angular(m.x * x + m.y * y + m.z * z)),
        );
    }
}

/// Fits the sheets of the neighbourhood of `p` within `radius` (input units), strongest mode
/// first, into `s.sheets`: quadric height fields with `quadric`, else planes. The spatial
/// Gaussian has σ = radius/2, flatter than the kernel's radius/3: one face of an edge has only
/// half the neighbours, and the fits' error there was mostly variance (docs/results.md).
pub fn fit(c: &Cloud, p: Vec3, radius: f32, quadric: bool, s: &mut SheetScratch) {
    c.tree.within_into(p, radius, &mut s.nbrs);
    fit_neighbours(c, p, radius, quadric, s);
}

/// [`fit`] of the cloud's point `i`, its neighbours found by
/// [`within_of_point`](crate::core::spatial::KdTree::within_of_point) (the
/// cloud's tree must be over its positions).
pub fn fit_point(c: &Cloud, i: usize, radius: f32, quadric: bool, s: &mut SheetScratch) {
    c.tree
        .within_of_point(c.positions, i, radius, &mut s.block, &mut s.nbrs);
    fit_neighbours(c, c.positions[i], radius, quadric, s);
}

/// [`fit`] over the neighbours in `s.nbrs`.
fn fit_neighbours(c: &Cloud, p: Vec3, radius: f32, quadric: bool, s: &mut SheetScratch) {
    s.sheets.clear();
    if s.nbrs.len() < 3 {
        return;
    }
    s.pos.clear();
    s.nrm.clear();
    s.pos
        .extend(s.nbrs.iter().map(|&j| c.positions[j as usize]));
    s.nrm.extend(s.nbrs.iter().map(|&j| c.normals[j as usize]));
    let inv = 1.0 / (2.0 * (radius / 2.0).powi(2));
    s.ws.clear();
    // The query point's own sample, where it is one, gets no say: an outlier would fit a
    // sheet through itself.
    s.ws.extend(s.pos.iter().map(|&q| {
        let d2 = (q - p).length_squared();
        if d2 > 0.0 {
            exp_neg(-d2 * inv)
        } else {
            0.0
        }
    }));
    let total = lanes::sum(&s.ws);
    let stride = s.nbrs.len().div_ceil(CANDIDATES);
    // The density only ranks the starts, so a subsample of the neighbours estimates it; the
    // shift and the fits see them all.
    let sample = s.nbrs.len().div_ceil(DENSITY_SAMPLES);
    s.all.fill(&s.nrm, &s.ws, 1);
    s.sub.fill(&s.nrm, &s.ws, sample);
    s.density.clear();
    let mean = s.all.mean();
    if s.all.within_cone(mean, NARROW_COS) {
        // Every pair of normals is within 25° (`SAME_MODE_COS`): one mode, whichever start
        // comes first, so the mean starts it and no density is needed.
        s.density.push((total, mean));
    } else {
        for a in (0..s.nbrs.len()).step_by(stride) {
            s.sub.kernel(s.nrm[a], &mut s.kernel);
            let d = lanes::sum(&s.kernel);
            s.density.push((d * sample as f32, s.nrm[a]));
        }
        s.density.sort_unstable_by(|x, y| y.0.total_cmp(&x.0));
    }
    let mut modes = [Vec3::ZERO; MAX_MODES];
    let mut found = 0;
    let min_weight = (MIN_SHARE * total).max(MIN_MODE_WEIGHT);
    for &(d, start) in &s.density {
        if found == MAX_MODES || d < min_weight {
            break;
        }
        if modes[..found].iter().any(|m| m.dot(start) > SAME_MODE_COS) {
            continue;
        }
        let mut m = start;
        let mut share = 0.0;
        // The first steps on the subsample; a start that drifts into a found mode stops there.
        let mut merged = false;
        for step in 0..SHIFT_STEPS {
            let last = step + 1 == SHIFT_STEPS;
            let normals = if last { &s.all } else { &s.sub };
            normals.kernel(m, &mut s.kernel);
            let k = &s.kernel;
            let sum = Vec3::new(
                lanes::dot(k, &normals.x),
                lanes::dot(k, &normals.y),
                lanes::dot(k, &normals.z),
            );
            let sw = lanes::sum(k);
            m = sum.normalize_or(m);
            share = sw / total;
            if modes[..found].iter().any(|o| o.dot(m) > SAME_MODE_COS) {
                merged = true;
                break;
            }
        }
        if merged || share * total < min_weight {
            continue;
        }
        modes[found] = m;
        found += 1;
    }
    // One density entry: the narrow cone, a single face.
    if found == 1 && s.split_blend && s.density.len() > 1 {
        if let Some(pair) = split_blend(&s.all, modes[0], min_weight) {
            modes[..2].copy_from_slice(&pair);
            found = 2;
        }
    }
    let modes = &modes[..found];
    for (mi, &m) in modes.iter().enumerate() {
        let k = s.sheets.len();
        if k == MAX_SHEETS {
            break;
        }
        let (head, tail) = s.sheet_ws.split_at_mut(k + 1);
        let mw = &mut head[k];
        s.all.kernel(m, mw);
        // A neighbour belongs to a mode only if its normal is not nearer another mode more
        // than 40° away. The angular kernel's tail is small, but at a 45° edge (0.013) the
        // many points of the face the query lies on outweighed the other face's own points
        // and tilted its sheet toward the query's, and no crease was found. Modes nearer than
        // 40° are left to share (at 3δ of noise such a pair is often one face, docs/results.md).
        let mut rivals = [Vec3::ZERO; MAX_MODES];
        let mut r = 0;
        for (o, &mo) in modes.iter().enumerate() {
            if o != mi && mo.dot(m) < DISTINCT_MODES_COS {
                rivals[r] = mo;
                r += 1;
            }
        }
        let rivals = &rivals[..r];
        let mut cut = false;
        if !rivals.is_empty() {
            for (w, n) in mw.iter_mut().zip(&s.nrm) {
                let own = m.dot(*n);
                if *w > 0.0 && rivals.iter().any(|mo| mo.dot(*n) > own) {
                    *w = 0.0;
                    cut = true;
                }
            }
        }
        if cut && lanes::sum(mw) < min_weight {
            continue;
        }
        let mut layers = 1;
        if let (Some(upper), Some(t)) = (
            tail.first_mut(),
            layer_split(&s.pos, p, m, mw, min_weight, radius),
        ) {
            // Two parallel layers in one mode (both walls of a slot whose normals were
            // oriented alike, or the two levels of a step): one sheet each.
            upper.clear();
            for (&q, w) in s.pos.iter().zip(mw.iter_mut()) {
                let above = m.dot(q - p) >= t;
                upper.push(if above { *w } else { 0.0 });
                if above {
                    *w = 0.0;
                }
            }
            layers = 2;
        }
        for l in k..k + layers {
            let items = s
                .pos
                .iter()
                .zip(&s.nrm)
                .zip(&s.sheet_ws[l])
                .map(|((&q, &nj), &w)| (q, nj, w));
            let (foot, normal) = if quadric {
                jet(p, m, items, radius)
            } else {
                jet::pca_plane(p, m, items)
            };
            s.sheets.push(Sheet {
                foot,
                normal,
                mode: m,
            });
        }
    }
    // Which side of each other sheet a sheet's own points lie on: its half of the edge.
    for a in 0..s.sheets.len() {
        s.side[a] = [1.0; MAX_SHEETS];
        for b in (0..s.sheets.len()).filter(|&b| b != a) {
            let (fb, nb) = (s.sheets[b].foot, s.sheets[b].normal);
            let sum: f32 = s
                .pos
                .iter()
                .zip(&s.sheet_ws[a])
                .map(|(&q, &w)| w * nb.dot(q - fb))
                .sum();
            s.side[a][b] = if sum < 0.0 { -1.0 } else { 1.0 };
        }
    }
}

/// Normals of a shallow edge (30–60°) blend across it (PCA normals average both faces within
/// their k nearest), and the blend fills the angle between the two faces' normals, so that the
/// densest start lies between them and its mode holds both faces (each within `SAME_MODE_COS`).
/// `m`'s normals split in two by angular 2-means, started from the normal farthest from `m`
/// and the one farthest from that: the two means replace `m` when they lie more than
/// `BLEND_MIN_COS` apart and each holds `min_weight`. A curved face may split too; the crease
/// its halves make is then the wedge test's to reject (`crease_distance`). A valley test (the
/// density between the two under 0.7 of theirs) rejected the half-pipe's rims as well, whose
/// blend fills the gap (docs/results.md, stop 45).
fn split_blend(n: &Normals, m: Vec3, min_weight: f32) -> Option<[Vec3; 2]> {
    let farthest = |from: Vec3| {
        let mut best = (f32::INFINITY, from);
        for (((&x, &y), &z), &w) in n.x.iter().zip(&n.y).zip(&n.z).zip(&n.w) {
            let c = from.dot(Vec3::new(x, y, z));
            if w > 0.0 && c < best.0 {
                best = (c, Vec3::new(x, y, z));
            }
        }
        best.1
    };
    let b0 = farthest(m);
    let mut c = [farthest(b0), b0];
    if c[0].dot(c[1]) > BLEND_MIN_COS {
        return None;
    }
    let mut weight = [0.0f32; 2];
    for _ in 0..BLEND_ROUNDS {
        let mut sum = [Vec3::ZERO; 2];
        weight = [0.0; 2];
        for (((&x, &y), &z), &w) in n.x.iter().zip(&n.y).zip(&n.z).zip(&n.w) {
            let v = Vec3::new(x, y, z);
            let k = usize::from(c[1].dot(v) > c[0].dot(v));
            sum[k] += w * v;
            weight[k] += w;
        }
        for k in 0..2 {
            c[k] = sum[k].normalize_or(c[k]);
        }
    }
    (c[0].dot(c[1]) < BLEND_MIN_COS && weight[0] >= min_weight && weight[1] >= min_weight)
        .then_some(c)
}

/// The two halves of a split mode must lie more than 30° apart (this cosine), as a crease.
const BLEND_MIN_COS: f32 = 0.866;

/// Rounds of the 2-means split.
const BLEND_ROUNDS: usize = 4;

/// Where `p` goes: the nearest point of the piecewise surface the sheets make, each sheet
/// kept on its own side of the others (the half-faces of a convex or a concave edge), with
/// the creases between pairs of sheets; the nearest sheet's foot when no candidate is valid.
/// Returns the point and its normal.
pub fn project(s: &SheetScratch, p: Vec3, min_angle_cos: f32) -> Option<(Vec3, Vec3)> {
    let sh = &s.sheets;
    let valid = |a: usize, x: Vec3| {
        (0..sh.len()).all(|b| {
            b == a
                || sh[a].normal.dot(sh[b].normal) > min_angle_cos
                || s.side[a][b] * sh[b].normal.dot(x - sh[b].foot) >= 0.0
        })
    };
    let mut best: Option<(f32, Vec3, Vec3)> = None;
    let mut consider = |d: f32, x: Vec3, n: Vec3| {
        if best.is_none_or(|b| d < b.0) {
            best = Some((d, x, n));
        }
    };
    for a in 0..sh.len() {
        if valid(a, sh[a].foot) {
            consider(sh[a].foot.distance_squared(p), sh[a].foot, sh[a].normal);
        }
        for b in a + 1..sh.len() {
            if let Some(x) = crease_point(&sh[a], &sh[b], p, min_angle_cos) {
                let n = if sh[a].foot.distance_squared(p) < sh[b].foot.distance_squared(p) {
                    sh[a].normal
                } else {
                    sh[b].normal
                };
                consider(x.distance_squared(p), x, n);
            }
        }
    }
    match best {
        Some((_, x, n)) => Some((x, n)),
        None => nearest(sh, p).map(|k| (sh[k].foot, sh[k].normal)),
    }
}

/// The height along `m` (from `p`) that splits one mode's weighted points into two layers, when
/// their heights fall into two clusters at least `LAYER_GAP` within-layer deviations apart,
/// each of at least `min_weight` and `LAYER_MIN_SHARE` of the mode: Otsu's split of a weighted
/// height histogram over ±`radius`. One pass: the bins keep each side's exact moments.
fn layer_split(
    positions: &[Vec3],
    p: Vec3,
    m: Vec3,
    ws: &[f32],
    min_weight: f32,
    radius: f32,
) -> Option<f32> {
    let scale = LAYER_BINS as f32 / (2.0 * radius);
    // Per bin: weight, weighted height, weighted squared height.
    let mut bins = [[0f32; 3]; LAYER_BINS];
    for (&q, &w) in positions.iter().zip(ws) {
        if w > 1e-3 {
            let h = m.dot(q - p);
            let b = (((h + radius) * scale).max(0.0) as usize).min(LAYER_BINS - 1);
            bins[b][0] += w;
            bins[b][1] += w * h;
            bins[b][2] += w * h * h;
        }
    }
    let total = bins
        .iter()
        .fold([0f32; 3], |a, b| [a[0] + b[0], a[1] + b[1], a[2] + b[2]]);
    let min_weight = min_weight.max(LAYER_MIN_SHARE * total[0]);
    let (mut best, mut cut) = (0.0, 0);
    let mut low = [0f32; 3];
    let mut split = ([0f32; 3], [0f32; 3]);
    for (b, bin) in bins.iter().enumerate().take(LAYER_BINS - 1) {
        for k in 0..3 {
            low[k] += bin[k];
        }
        let high: [f32; 3] = std::array::from_fn(|k| total[k] - low[k]);
        if low[0] < min_weight || high[0] < min_weight {
            continue;
        }
        let d = high[1] / high[0] - low[1] / low[0];
        let score = low[0] * high[0] * d * d;
        if score > best {
            (best, cut) = (score, b + 1);
            split = (low, high);
        }
    }
    if cut == 0 {
        return None;
    }
    // The separation against the pooled within-layer spread.
    let stats = |[w, sh, shh]: [f32; 3]| {
        let mean = sh / w;
        (w, mean, (shh / w - mean * mean).max(0.0))
    };
    let (lower, upper) = (stats(split.0), stats(split.1));
    let within = (lower.0 * lower.2 + upper.0 * upper.2) / (lower.0 + upper.0);
    let gap = upper.1 - lower.1;
    (gap * gap > LAYER_GAP * LAYER_GAP * within).then_some(cut as f32 / scale - radius)
}

/// Projects `p` onto a weighted quadric height field (jet of degree 2) over the points' PCA
/// plane, oriented toward `m`: the positions alone decide it, so neighbours whose normals the
/// edge blurred do not tilt it, and it follows curved faces that a plane would cut. The jet's
/// step off the plane is shrunk by how little the data support it (`1 − k·var/step²`, a
/// positive-part James–Stein factor): on a flat face, and most on a one-sided one, the
/// quadric's extra terms would only add variance to the foot.
fn jet(
    p: Vec3,
    m: Vec3,
    items: impl Iterator<Item = (Vec3, Vec3, f32)>,
    radius: f32,
) -> (Vec3, Vec3) {
    let ((foot, n), j) = jet::plane_and_jet(p, m, items, 0.0);
    match j {
        Some(j) => {
            let (x, up) = j.at(Vec2::ZERO);
            if !x.is_finite() || (x - foot).length() > radius {
                return (foot, n);
            }
            (x, up)
        }
        None => (foot, n),
    }
}

impl SheetScratch {
    /// The neighbours the last [`fit`] read: every point within its radius.
    pub fn neighbours(&self) -> &[u32] {
        &self.nbrs
    }
}

/// Index of the sheet nearest to `p`, if any.
pub fn nearest(sheets: &[Sheet], p: Vec3) -> Option<usize> {
    (0..sheets.len()).min_by(|&a, &b| {
        sheets[a]
            .foot
            .distance_squared(p)
            .total_cmp(&sheets[b].foot.distance_squared(p))
    })
}

/// Steps of the alternating projection onto two jets in [`jet_crease`].
const JET_CREASE_STEPS: usize = 4;

/// A point near `p` where the surfaces of jets `a` and `b` meet: the crease of their tangent
/// planes under the last estimate, a few times over; `None` when those planes are within
/// `min_angle_cos` of parallel.
pub(crate) fn jet_crease(a: &Jet, b: &Jet, p: Vec3, min_angle_cos: f32) -> Option<Vec3> {
    let mut x = p;
    for _ in 0..JET_CREASE_STEPS {
        let ((fa, na), (fb, nb)) = (a.under(x), b.under(x));
        x = plane_crease(fa, na, fb, nb, x, min_angle_cos)?;
    }
    x.is_finite().then_some(x)
}

/// The point nearest to `p` on the line where the tangent planes of sheets `a` and `b` meet;
/// `None` when they are within `min_angle_cos` of parallel.
pub fn crease_point(a: &Sheet, b: &Sheet, p: Vec3, min_angle_cos: f32) -> Option<Vec3> {
    plane_crease(a.foot, a.normal, b.foot, b.normal, p, min_angle_cos)
}

/// The point nearest to `p` on the line where the planes through `fa` and `fb` with unit
/// normals `na` and `nb` meet; `None` when they are within `min_angle_cos` of parallel.
pub fn plane_crease(
    fa: Vec3,
    na: Vec3,
    fb: Vec3,
    nb: Vec3,
    p: Vec3,
    min_angle_cos: f32,
) -> Option<Vec3> {
    let c = na.dot(nb);
    if c.abs() > min_angle_cos {
        return None;
    }
    let (da, db) = (na.dot(p - fa), nb.dot(p - fb));
    let det = 1.0 - c * c;
    let alpha = (da - c * db) / det;
    let beta = (db - c * da) / det;
    let x = p - alpha * na - beta * nb;
    x.is_finite().then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::spatial::{delta, KdTree};

    /// The test cloud over `pos` and `nrm`, and its δ.
    fn cloud<'a>(pos: &'a [Vec3], nrm: &'a [Vec3], tree: &'a KdTree) -> (Cloud<'a>, f32) {
        let d = delta(pos, tree);
        let c = Cloud {
            positions: pos,
            normals: nrm,
            tree,
            delta: d,
        };
        (c, d)
    }

    /// A 90° ridge: the planes z = 0 (x < 0) and x = 0 (z < 0) with outward normals, sampled
    /// on a jittered grid, with `noise` along the normals.
    fn ridge(noise: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let (mut p, mut n) = (Vec::new(), Vec::new());
        let h = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        for i in 0..40 {
            for j in 0..40 {
                let (u, v) = (-(i as f32) * 0.05 - 0.025, j as f32 * 0.05 - 1.0);
                p.push(Vec3::new(u, v, noise * h(i, j)));
                n.push(Vec3::Z);
                p.push(Vec3::new(noise * h(j, i), v, u));
                n.push(Vec3::X);
            }
        }
        (p, n)
    }

    #[test]
    fn a_ridge_has_two_sheets_and_points_go_to_their_own_face() {
        let (pos, nrm) = ridge(0.02);
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        // 1.5 grid steps from the edge on the top face, lifted by 0.01.
        let q = Vec3::new(-0.075, 0.0, 0.01);
        fit(&c, q, 8.0 * d, false, &mut s);
        assert_eq!(s.sheets.len(), 2, "{:?}", s.sheets);
        let i = nearest(&s.sheets, q).unwrap();
        let sh = s.sheets[i];
        assert!(sh.normal.dot(Vec3::Z) > 0.999, "{sh:?}");
        assert!(sh.foot.z.abs() < 0.005, "{sh:?}");
        let other = s.sheets[1 - i];
        let x = crease_point(&sh, &other, q, 0.866).unwrap();
        assert!(
            x.x.abs() < 0.005 && x.z.abs() < 0.005 && x.y.abs() < 1e-3,
            "{x}"
        );
        // Far from the edge there is one sheet, the plane.
        fit(&c, Vec3::new(-1.5, 0.0, 0.01), 8.0 * d, true, &mut s);
        assert_eq!(s.sheets.len(), 1, "{:?}", s.sheets);
        assert!(s.sheets[0].foot.z.abs() < 0.005);
    }

    #[test]
    fn regression_at_a_45_degree_edge_the_other_face_s_sheet_is_not_tilted_toward_the_query_s() {
        // The plane z = 0 (x < 0) and a face falling away from it at 45° (x > 0), on a
        // jittered grid with exact normals. Before modes stopped sharing neighbours, the
        // second sheet of a query on the first face came out tilted 20–35° toward it, so the
        // two met at under the crease angle and the edge got no edge points.
        let t = std::f32::consts::FRAC_PI_4;
        let (down, nb) = (
            Vec3::new(t.cos(), 0.0, -t.sin()),
            Vec3::new(t.sin(), 0.0, t.cos()),
        );
        let h = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..40 {
            for j in 0..40 {
                let (u, v) = (
                    i as f32 * 0.05 + 0.025 + 0.01 * h(i, j),
                    j as f32 * 0.05 - 1.0,
                );
                pos.push(Vec3::new(-u, v, 0.0));
                nrm.push(Vec3::Z);
                pos.push(down * u + Vec3::new(0.0, v, 0.0));
                nrm.push(nb);
            }
        }
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        for x in [-0.5, -1.5, -2.5] {
            let q = Vec3::new(x * d, 0.0, 0.0);
            fit(&c, q, 8.0 * d, true, &mut s);
            assert_eq!(s.sheets.len(), 2, "at {x}δ: {:?}", s.sheets);
            let other = s.sheets.iter().find(|sh| sh.mode.dot(nb) > 0.9).unwrap();
            assert!(other.normal.dot(nb) > 0.999, "at {x}δ: {other:?}");
            let own = s
                .sheets
                .iter()
                .find(|sh| sh.mode.dot(Vec3::Z) > 0.9)
                .unwrap();
            let e = crease_point(own, other, q, 0.866).unwrap();
            assert!(e.x.hypot(e.z) < 0.05 * d, "at {x}δ: crease point {e}");
        }
    }

    #[test]
    fn regression_a_strip_of_one_modes_points_does_not_tilt_its_sheet_off_its_normals() {
        // A plane z = 0 and, across it, one line of points (along y) whose normals are +x: the
        // line's own PCA plane could be any plane through it, and z = 0 fits its jitter best.
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..30 {
            for j in 0..30 {
                pos.push(Vec3::new(
                    i as f32 * 0.05 - 0.75,
                    j as f32 * 0.05 - 0.75,
                    0.0,
                ));
                nrm.push(Vec3::Z);
            }
        }
        for j in 0..60 {
            let jitter = ((j * 7919) % 13) as f32 / 13.0 - 0.5;
            pos.push(Vec3::new(
                0.1 + 0.02 * jitter,
                j as f32 * 0.025 - 0.75,
                -0.05,
            ));
            nrm.push(Vec3::X);
        }
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        for quadric in [false, true] {
            fit(&c, Vec3::new(0.05, 0.0, 0.0), 8.0 * d, quadric, &mut s);
            let strip = s.sheets.iter().find(|sh| sh.mode.dot(Vec3::X) > 0.9);
            let strip = strip.unwrap_or_else(|| panic!("no sheet for the strip: {:?}", s.sheets));
            assert!(strip.normal.dot(Vec3::X) > 0.9, "{strip:?}");
        }
    }

    /// A jittered grid over [-1, 1]² with spacing 0.05, lifted by `height`, plus `noise` in z.
    fn patch(height: impl Fn(f32, f32) -> f32, noise: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let (mut p, mut n) = (Vec::new(), Vec::new());
        let h = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        for i in 0..41 {
            for j in 0..41 {
                let (x, y) = (i as f32 * 0.05 - 1.0, j as f32 * 0.05 - 1.0);
                p.push(Vec3::new(x, y, height(x, y) + noise * h(i, j)));
                n.push(Vec3::Z);
            }
        }
        (p, n)
    }

    /// Mean |foot.z − height| of the jet over the inner points of the patch.
    fn jet_error(height: impl Fn(f32, f32) -> f32 + Copy, noise: f32, quadric: bool) -> f32 {
        let (pos, nrm) = patch(height, noise);
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        let inner: Vec<Vec3> = pos
            .iter()
            .copied()
            .filter(|p| p.x.abs() < 0.5 && p.y.abs() < 0.5)
            .collect();
        let sum: f32 = inner
            .iter()
            .map(|&p| {
                fit(&c, p, 8.0 * d, quadric, &mut s);
                let f = s.sheets[nearest(&s.sheets, p).unwrap()].foot;
                (f.z - height(f.x, f.y)).abs()
            })
            .sum();
        sum / inner.len() as f32
    }

    #[test]
    fn the_jet_keeps_a_curved_patch_and_adds_little_noise_on_a_flat_one() {
        // Flat and noisy: the quadric's extra terms have no support, so they are shrunk away
        // (here the jet's error is 1.33 times the plane's; unshrunk, 1.82 times).
        let flat = |_: f32, _: f32| 0.0;
        let (plane, jet) = (jet_error(flat, 0.06, false), jet_error(flat, 0.06, true));
        assert!(jet < 1.5 * plane, "flat: plane {plane}, jet {jet}");
        // A sphere cap of radius 2 (40 grid steps) with little noise: the plane cuts it, the
        // jet follows it.
        let cap = |x: f32, y: f32| 2.0 - (4.0 - x * x - y * y).sqrt();
        let (plane, jet) = (jet_error(cap, 0.01, false), jet_error(cap, 0.01, true));
        assert!(jet < 0.3 * plane, "cap: plane {plane}, jet {jet}");
    }

    #[test]
    fn regression_an_outlier_with_a_few_like_minded_neighbours_is_not_held_off_the_surface() {
        // Four points 0.3 (six grid steps) above a plane, their normals all +x and spread in
        // y and z: the mode of their normals would make a sheet x = const through the query.
        let (mut pos, mut nrm) = patch(|_, _| 0.0, 0.0);
        for (dy, dz) in [(0.0, 0.0), (0.03, 0.01), (-0.02, 0.03), (0.01, -0.03)] {
            pos.push(Vec3::new(0.0, dy, 0.3 + dz));
            nrm.push(Vec3::X);
        }
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        let q = Vec3::new(0.0, 0.0, 0.3);
        for quadric in [false, true] {
            fit(&c, q, 8.0 * d, quadric, &mut s);
            let (x, _) = project(&s, q, 0.866).expect("a sheet");
            assert!(x.z.abs() < 0.02, "{x} from {:?}", s.sheets);
        }
    }

    #[test]
    fn regression_flipped_normals_in_a_slot_do_not_pull_both_walls_to_its_middle() {
        // The walls x = 0 and x = 0.3 of a slot, six grid steps apart, their normals oriented
        // alike (+x; the far wall's should be −x): one mode, and one plane through both walls
        // would sit in the slot's middle.
        let h = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..41 {
            for j in 0..41 {
                let (y, z) = (i as f32 * 0.05 - 1.0, j as f32 * 0.05 - 1.0);
                for (k, x) in [0.0, 0.3].into_iter().enumerate() {
                    pos.push(Vec3::new(x + 0.02 * h(i + 50 * k as i32, j), y, z));
                    nrm.push(Vec3::X);
                }
            }
        }
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        for quadric in [false, true] {
            for q in [Vec3::new(0.01, 0.0, 0.0), Vec3::new(0.29, 0.1, -0.2)] {
                fit(&c, q, 8.0 * d, quadric, &mut s);
                let (x, _) = project(&s, q, 0.866).expect("a sheet");
                let wall = if q.x < 0.15 { 0.0 } else { 0.3 };
                assert!((x.x - wall).abs() < 0.01, "{x} from {q}: {:?}", s.sheets);
            }
        }
    }

    #[test]
    fn regression_a_few_stragglers_off_a_tight_face_are_not_a_layer() {
        // After a pass has pulled a face tight, six points left 0.15 (three grid steps) above
        // it are far apart from it in units of its spread, but only a few: not a layer.
        let (mut pos, mut nrm) = patch(|_, _| 0.0, 0.002);
        for k in 0..6 {
            let (dx, dy) = ((k % 3) as f32 * 0.02 - 0.02, (k / 3) as f32 * 0.02 - 0.01);
            pos.push(Vec3::new(dx, dy, 0.15));
            nrm.push(Vec3::Z);
        }
        let tree = KdTree::new(&pos);
        let (c, d) = cloud(&pos, &nrm, &tree);
        let mut s = SheetScratch::default();
        let q = Vec3::new(0.0, 0.0, 0.15);
        for quadric in [false, true] {
            fit(&c, q, 8.0 * d, quadric, &mut s);
            let (x, _) = project(&s, q, 0.866).expect("a sheet");
            assert!(x.z.abs() < 0.05, "{x} from {:?}", s.sheets);
        }
    }

    #[test]
    fn one_noisy_or_curved_face_is_one_layer() {
        // Uniform noise of ±0.6 grid steps: a flat spread of heights, the closest one face
        // comes to two layers; and a sphere cap, whose heights grow away from the query.
        let cap = |x: f32, y: f32| 2.0 - (4.0 - x * x - y * y).sqrt();
        for (pos, nrm) in [patch(|_, _| 0.0, 0.06), patch(cap, 0.01)] {
            let tree = KdTree::new(&pos);
            let (c, d) = cloud(&pos, &nrm, &tree);
            let mut s = SheetScratch::default();
            for &p in pos.iter().filter(|p| p.x.abs() < 0.6 && p.y.abs() < 0.6) {
                fit(&c, p, 8.0 * d, true, &mut s);
                assert_eq!(s.sheets.len(), 1, "at {p}: {:?}", s.sheets);
            }
        }
    }

    #[test]
    fn a_narrow_cone_of_normals_is_one_mode_and_a_30_degree_edge_is_not() {
        let tilt = |deg: f32| {
            let r = deg.to_radians();
            Vec3::new(r.sin(), 0.0, r.cos())
        };
        let mut n = Normals::default();
        n.fill(&[tilt(-10.0), tilt(0.0), tilt(10.0)], &[1.0; 3], 1);
        assert!(n.within_cone(n.mean(), NARROW_COS));
        n.fill(&[tilt(-15.0), tilt(15.0)], &[1.0; 2], 1);
        assert!(!n.within_cone(n.mean(), NARROW_COS));
        // The query's own sample (weight 0) does not count.
        n.fill(&[tilt(0.0), tilt(90.0)], &[1.0, 0.0], 1);
        assert!(n.within_cone(n.mean(), NARROW_COS));
    }

    #[test]
    fn a_blended_mode_between_two_faces_splits_and_a_narrow_spread_does_not() {
        let tilt = |deg: f32| {
            let r = deg.to_radians();
            Vec3::new(r.sin(), 0.0, r.cos())
        };
        // A 50° edge as PCA normals see it: each face's normals, and a blend filling the angle
        // between (the mean of all lies at 25°, within 25° of either face).
        let mut nrm: Vec<Vec3> = Vec::new();
        nrm.extend((0..30).map(|i| tilt(-2.0 + (i % 5) as f32)));
        nrm.extend((0..30).map(|i| tilt(48.0 + (i % 5) as f32)));
        nrm.extend((0..20).map(|i| tilt(5.0 + 2.0 * i as f32)));
        let mut n = Normals::default();
        n.fill(&nrm, &vec![1.0; nrm.len()], 1);
        let [a, b] = split_blend(&n, tilt(25.0), 4.0).expect("two faces");
        let (lo, hi) = if a.x < b.x { (a, b) } else { (b, a) };
        let deg = |v: Vec3| v.x.atan2(v.z).to_degrees();
        assert!(deg(lo) < 10.0 && deg(hi) > 40.0, "{} {}", deg(lo), deg(hi));
        // Normals within 30° of each other stay one mode.
        let narrow: Vec<Vec3> = (0..40).map(|i| tilt(-14.0 + 0.7 * i as f32)).collect();
        n.fill(&narrow, &vec![1.0; narrow.len()], 1);
        assert!(split_blend(&n, tilt(0.0), 4.0).is_none());
        // A side too light for a mode does not split off.
        let mut lone = nrm[..30].to_vec();
        lone.extend([tilt(50.0), tilt(51.0)]);
        n.fill(&lone, &vec![1.0; lone.len()], 1);
        assert!(split_blend(&n, tilt(3.0), 4.0).is_none());
    }

    #[test]
    fn parallel_sheets_have_no_crease_point() {
        let a = Sheet {
            foot: Vec3::ZERO,
            normal: Vec3::Z,
            mode: Vec3::Z,
        };
        let b = Sheet {
            foot: Vec3::X,
            normal: Vec3::new(0.0, 0.1, 1.0).normalize(),
            mode: Vec3::Z,
        };
        assert!(crease_point(&a, &b, Vec3::ZERO, 0.866).is_none());
    }
}
