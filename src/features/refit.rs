//! Guided refit: after the sheet passes have pulled each face tight, a wider fit per near-edge
//! point over the input samples of its own face only. The smoothed cloud says which samples
//! belong to the point's face (their smoothed normal agrees and their smoothed position lies on
//! the point's surface); the fit then reads those samples' input positions, whose noise is
//! independent, so the wider support removes most of the variance a one-sided fit at the
//! sheets' radius leaves next to an edge (docs/results.md).

use glam::Vec3;

use crate::core::kernel::exp_neg;
use crate::core::progress::Progress;
use crate::core::spatial::KdTree;
use crate::features::jet::{self, Jet};

/// The refit's support radius, in multiples of the sheets' radius (32δ at R = 8δ): on the val
/// split 24δ, 32δ and 40δ gave near-edge D2M ratios 0.64, 0.57 and 0.54 at 1.5δ, but 40δ made
/// smoothing slower than RIMLS (docs/results.md).
pub const SUPPORT: f32 = 4.0;

/// The face's surface is fitted to at most about this many smoothed samples: its shape need
/// only be right to a fraction of the tolerance, and the smoothed samples are tight.
const LABEL_SAMPLES: usize = 256;

/// Refit rounds, each guided by the last.
pub const ROUNDS: usize = 2;

/// A smoothed sample is on the point's face when it lies within this of the point's surface,
/// in δ: the sheet passes leave a face a few tenths of δ thick.
const TOLERANCE: f32 = 1.0;

/// ... and its smoothed normal is within 25° of the point's.
const MIN_COS: f32 = 0.906;

/// A refit that moves a point further than this, in δ, has reached past its face (a fillet, a
/// small feature): the point keeps its position.
const MAX_STEP: f32 = 1.0;

/// Fewer samples' weight than this on the face is no wider support.
const MIN_WEIGHT: f32 = 8.0;

/// A face keeps its curvature terms only where they cut its residuals this much: an F
/// statistic, on 3 and about the effective count of degrees of freedom. Over 32δ, on one side
/// of an edge, a quadric fitted to a flat face's noisy samples bent at the edge. On eight val
/// parts, near-edge D2M at 1.5δ went from 0.59 × the best peer's without the test to 0.54, 0.51,
/// 0.50 and 0.50 with 2, 4, 10 and 30. At 30 curved faces went flat: on the revolved part
/// 2000004, D2M of all points rose to 0.53 × (0.50 without the test, 0.48 at 10;
/// docs/results.md).
const CURVATURE_F: f64 = 10.0;

/// Per-thread buffers.
#[derive(Default)]
struct Scratch {
    /// The neighbours whose smoothed normal agrees with the point's: the others have no
    /// weight in any loop, and dropping them first made the refits a third faster.
    nbrs: Vec<u32>,
    /// Each kept neighbour's rank in the tree's answer: the label fits subsample by it.
    rank: Vec<u32>,
    /// The neighbours' smoothed positions, gathered once: the label rounds read them often.
    pos: Vec<Vec3>,
    /// Spatial weight times normal agreement.
    base: Vec<f32>,
    ws: Vec<f32>,
}

/// A smoothed cloud and the input positions it came from, in the same order.
#[derive(Clone, Copy)]
pub struct Guide<'a> {
    /// Input positions.
    pub input: &'a [Vec3],
    /// Smoothed positions.
    pub positions: &'a [Vec3],
    /// Smoothed unit normals.
    pub normals: &'a [Vec3],
    /// δ of the input (input units).
    pub delta: f32,
}

/// One point's refit: its position and normal on its face's surface, and that surface.
#[derive(Debug, Clone, Copy)]
pub struct Refit {
    /// The point projected onto its face.
    pub position: Vec3,
    /// The face's unit normal there.
    pub normal: Vec3,
    /// The face's surface: a jet of the face's input samples over `SUPPORT` × the sheets' radius.
    pub face: Jet,
    /// Those samples' residual deviation from it, trimmed of outliers (input units): the
    /// noise, without a misfit where a few samples of a fillet or a neighbour got in. NaN
    /// unless asked for.
    pub deviation: f32,
}

/// Band points in one cell of this size (in δ) whose smoothed normals agree share one face:
/// a jet over 32δ barely changes across a few δ, and one fit per point was a third of the
/// smoothing's time (docs/results.md).
const SHARE_CELL: f32 = 6.0;

/// ... agree: within 8°.
const SHARE_COS: f32 = 0.99;

/// Refits the points where `band` is set, over `SUPPORT` times the sheets' radius
/// `sheet_radius` (input units); the others, and those whose refit fails or steps too far, get
/// `None`. Measures each face's deviation when `deviation` (the last round: edge points read
/// it).
pub fn refit(
    g: Guide,
    band: &[bool],
    sheet_radius: f32,
    deviation: bool,
    progress: &Progress,
    step: &str,
) -> Vec<Option<Refit>> {
    let tree = KdTree::new(g.positions);
    let groups = share_groups(g, band);
    let fitted = progress.map_indexed(groups.len(), step, |k| {
        let (centre, members) = (groups[k].0, &groups[k].1);
        thread_local!(static S: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default()));
        S.with(|s| {
            let s = &mut *s.borrow_mut();
            let within = |r: &Refit, x: Vec3| {
                r.position.is_finite() && r.position.distance(x) <= MAX_STEP * g.delta
            };
            let shared = refit_point(g, &tree, centre as usize, sheet_radius, deviation, s);
            members
                .iter()
                .filter_map(|&i| {
                    let x = g.positions[i as usize];
                    let on_shared = shared.and_then(|face| {
                        let (position, normal) = face.face.under(x);
                        let r = Refit {
                            position,
                            normal,
                            ..face
                        };
                        within(&r, x).then_some(r)
                    });
                    // A member the shared face does not take gets its own fit, as it would
                    // without sharing.
                    let r = on_shared.or_else(|| {
                        (i != centre)
                            .then(|| {
                                refit_point(g, &tree, i as usize, sheet_radius, deviation, s)
                            })
                            .flatten()
                            .filter(|r| within(r, x))
                    })?;
                    Some((i, r))
                })
                .collect::<Vec<(u32, Refit)>>()
        })
    });
    let mut out = vec![None; g.positions.len()];
    for (i, r) in fitted.into_iter().flatten() {
        out[i as usize] = Some(r);
    }
    out
}

/// The band points in groups that share a face: (the member whose fit they share, the
/// members), grouped by [`SHARE_CELL`] and [`SHARE_COS`], and within [`TOLERANCE`] of one
/// plane. Deterministic: the groups and their
/// order depend on the points alone.
fn share_groups(g: Guide, band: &[bool]) -> Vec<(u32, Vec<u32>)> {
    let cell = SHARE_CELL * g.delta;
    let mut keyed: Vec<([i32; 3], u32)> = (0..g.positions.len())
        .filter(|&i| band[i])
        .map(|i| {
            let c = (g.positions[i] / cell).floor();
            ([c.x as i32, c.y as i32, c.z as i32], i as u32)
        })
        .collect();
    keyed.sort_unstable();
    let mut groups = Vec::new();
    let mut rest: Vec<u32> = Vec::new();
    for run in keyed.chunk_by(|a, b| a.0 == b.0) {
        rest.clear();
        rest.extend(run.iter().map(|&(_, i)| i));
        while let Some(&first) = rest.first() {
            let (x0, n0) = (g.positions[first as usize], g.normals[first as usize]);
            // One face: normals that agree, and positions on one plane (not both walls of a
            // slot).
            let (members, others): (Vec<u32>, Vec<u32>) = rest.iter().partition(|&&i| {
                let j = i as usize;
                g.normals[j].dot(n0) >= SHARE_COS
                    && n0.dot(g.positions[j] - x0).abs() <= TOLERANCE * g.delta
            });
            rest = others;
            // The fit is centred on the member nearest the group's centroid.
            let c = members
                .iter()
                .map(|&i| g.positions[i as usize])
                .sum::<Vec3>()
                / members.len() as f32;
            let centre = *members
                .iter()
                .min_by(|&&a, &&b| {
                    let (pa, pb) = (g.positions[a as usize], g.positions[b as usize]);
                    pa.distance_squared(c).total_cmp(&pb.distance_squared(c))
                })
                .unwrap_or(&first);
            groups.push((centre, members));
        }
    }
    groups
}

/// Point `i`'s projection onto the jet of the input samples on its face.
fn refit_point(
    g: Guide,
    tree: &KdTree,
    i: usize,
    sheet_radius: f32,
    deviation: bool,
    s: &mut Scratch,
) -> Option<Refit> {
    let radius = SUPPORT * sheet_radius;
    let (x, n) = (g.positions[i], g.normals[i]);
    tree.within_into(x, radius, &mut s.nbrs);
    let stride = s.nbrs.len().div_ceil(LABEL_SAMPLES);
    s.rank.clear();
    // As in the sheets, the point's own sample gets no say.
    for k in 0..s.nbrs.len() {
        let j = s.nbrs[k] as usize;
        if j != i && g.normals[j].dot(n) >= MIN_COS {
            s.nbrs[s.rank.len()] = j as u32;
            s.rank.push(k as u32);
        }
    }
    s.nbrs.truncate(s.rank.len());
    s.pos.clear();
    s.pos
        .extend(s.nbrs.iter().map(|&j| g.positions[j as usize]));
    let inv = 1.0 / (2.0 * (radius / 2.0).powi(2));
    s.base.clear();
    s.base.extend(
        s.pos
            .iter()
            .map(|&q| exp_neg(-(q - x).length_squared() * inv)),
    );
    let inv_t = 1.0 / (2.0 * (TOLERANCE * g.delta).powi(2));
    let gate = |r: f32| exp_neg(-r * r * inv_t);
    // The face grows from the point: first the samples near its tangent plane within the
    // sheets' radius (a parallel wall beyond the tolerance drops out), then those near the
    // surface fitted to them, then those near the surface refitted to these.
    let near = sheet_radius * sheet_radius;
    s.ws.clear();
    s.ws.extend(s.pos.iter().zip(&s.base).map(|(&q, &w)| {
        let d = q - x;
        if d.length_squared() > near {
            0.0
        } else {
            w * gate(n.dot(d))
        }
    }));
    let mut sw = 0.0;
    for _ in 0..2 {
        let face = jet(x, n, s, g.positions, g.normals, stride)?;
        for ((&q, &b), w) in s.pos.iter().zip(&s.base).zip(s.ws.iter_mut()) {
            *w = b * gate(face.residual(q));
        }
        // Summed apart, so that the loop above vectorises.
        sw = s.ws.iter().sum();
    }
    if sw < MIN_WEIGHT {
        return None;
    }
    let face = jet(x, n, s, g.input, g.normals, 1)?;
    let (position, normal) = face.under(x);
    let deviation = if deviation {
        trimmed_deviation(&face, s, g.input)
    } else {
        f32::NAN
    };
    position.is_finite().then_some(Refit {
        position,
        normal,
        face,
        deviation,
    })
}

/// Trimming rounds of [`trimmed_deviation`].
const TRIM_ROUNDS: usize = 3;

/// Residuals beyond this many deviations are trimmed.
const TRIM_AT: f32 = 2.5;

/// The weighted RMS residual of the neighbours' positions in `from` from `face`, recomputed
/// over those within `TRIM_AT` of the last estimate.
fn trimmed_deviation(face: &Jet, s: &mut Scratch, from: &[Vec3]) -> f32 {
    s.base.clear();
    s.base.extend(
        s.nbrs
            .iter()
            .map(|&j| face.residual(from[j as usize]).powi(2)),
    );
    let mut var = f32::INFINITY;
    for _ in 0..=TRIM_ROUNDS {
        let cut = TRIM_AT * TRIM_AT * var;
        let (mut sw, mut swr) = (0.0f32, 0.0f32);
        for (&r2, &w) in s.base.iter().zip(&s.ws) {
            if r2 <= cut {
                sw += w;
                swr += w * r2;
            }
        }
        if sw <= 0.0 {
            break;
        }
        var = swr / sw;
    }
    var.sqrt()
}

/// The jet of the weighted neighbours' positions in `from` (every `stride`-th of the tree's
/// answer), over their PCA plane near `x`.
fn jet(
    x: Vec3,
    n: Vec3,
    s: &Scratch,
    from: &[Vec3],
    normals: &[Vec3],
    stride: usize,
) -> Option<Jet> {
    let items = || {
        s.nbrs
            .iter()
            .zip(&s.ws)
            .zip(&s.rank)
            .filter(move |(_, &k)| stride <= 1 || (k as usize).is_multiple_of(stride))
            .map(|((&j, &w), _)| (from[j as usize], normals[j as usize], w))
    };
    jet::plane_and_jet(x, n, items(), CURVATURE_F).1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::spatial::delta;
    use crate::features::sheets::{self, SheetScratch};
    use crate::local::representation::Cloud;

    /// The refit at R = 8δ of the `band` points of `noisy`, guided by the clean positions.
    fn refit_guided_by_clean(
        noisy: &[Vec3],
        clean: &[Vec3],
        nrm: &[Vec3],
        band: &[bool],
        d: f32,
    ) -> Vec<Option<Refit>> {
        let guide = Guide {
            input: noisy,
            positions: clean,
            normals: nrm,
            delta: d,
        };
        refit(guide, band, 8.0 * d, false, &Progress::hidden(), "refit")
    }

    /// Uniform noise in [−0.5, 0.5] from a grid index.
    fn h(i: i32, j: i32) -> f32 {
        ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5
    }

    #[test]
    fn next_to_an_edge_the_wide_refit_beats_a_one_sided_fit_at_the_sheets_radius() {
        // A 90° ridge, the planes z = 0 (x < 0) and x = 0 (z < 0), on a 0.05 grid with uniform
        // noise of deviation 1.5 grid steps along the normals; the guide is the clean ridge.
        let amp = 1.5 * 0.05 * 12f32.sqrt();
        let (mut clean, mut noisy, mut nrm) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..50 {
            for j in 0..80 {
                let (u, v) = (-(i as f32) * 0.05 - 0.025, j as f32 * 0.05 - 2.0);
                clean.push(Vec3::new(u, v, 0.0));
                noisy.push(Vec3::new(u, v, amp * h(i, j)));
                nrm.push(Vec3::Z);
                clean.push(Vec3::new(0.0, v, u));
                noisy.push(Vec3::new(amp * h(j + 100, i), v, u));
                nrm.push(Vec3::X);
            }
        }
        let tree = KdTree::new(&noisy);
        let d = delta(&clean, &KdTree::new(&clean));
        // Points within 2δ of the edge, away from the ridge's ends.
        let near: Vec<usize> = (0..clean.len())
            .filter(|&i| clean[i].x.min(clean[i].z) > -2.0 * d && clean[i].y.abs() < 1.0)
            .collect();
        let off = |i: usize, p: Vec3| if nrm[i] == Vec3::Z { p.z } else { p.x }.abs() / d;
        let band: Vec<bool> = (0..clean.len()).map(|i| near.contains(&i)).collect();
        let out = refit_guided_by_clean(&noisy, &clean, &nrm, &band, d);
        let wide = near
            .iter()
            .map(|&i| off(i, out[i].expect("refit").position))
            .sum::<f32>()
            / near.len() as f32;
        let c = Cloud {
            positions: &noisy,
            normals: &nrm,
            tree: &tree,
            delta: d,
        };
        let mut s = SheetScratch::default();
        let narrow = near
            .iter()
            .map(|&i| {
                sheets::fit(&c, clean[i], 8.0 * d, true, &mut s);
                off(i, sheets::project(&s, clean[i], 0.866).expect("a sheet").0)
            })
            .sum::<f32>()
            / near.len() as f32;
        // Measured: 0.025δ against 0.14δ.
        assert!(wide < 0.3 * narrow, "refit {wide}δ, sheets at 8δ {narrow}δ");
    }

    #[test]
    fn shared_faces_hold_each_band_point_once_and_never_span_an_edge() {
        // Both faces of a 90° ridge on a 0.05 grid, every point in the band.
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..30 {
            for j in 0..40 {
                let (u, v) = (-(i as f32) * 0.05 - 0.025, j as f32 * 0.05 - 1.0);
                pos.extend([Vec3::new(u, v, 0.0), Vec3::new(0.0, v, u)]);
                nrm.extend([Vec3::Z, Vec3::X]);
            }
        }
        let d = delta(&pos, &KdTree::new(&pos));
        let g = Guide {
            input: &pos,
            positions: &pos,
            normals: &nrm,
            delta: d,
        };
        let band: Vec<bool> = (0..pos.len()).map(|i| i % 3 != 0).collect();
        let groups = share_groups(g, &band);
        let mut seen = vec![0; pos.len()];
        for (centre, members) in &groups {
            assert!(members.contains(centre));
            let n = nrm[*centre as usize];
            for &m in members {
                seen[m as usize] += 1;
                assert_eq!(nrm[m as usize], n, "group of {centre} spans the edge");
                let gap = pos[m as usize] - pos[*centre as usize];
                assert!(gap.abs().max_element() < SHARE_CELL * d, "{gap}");
            }
        }
        for i in 0..pos.len() {
            assert_eq!(seen[i], usize::from(band[i]), "point {i}");
        }
        // Sharing is what makes the refit fast: over four points a fit here.
        assert!(groups.len() * 4 < band.iter().filter(|&&b| b).count());
    }

    #[test]
    fn regression_parallel_walls_in_one_normal_mode_are_refit_apart() {
        // The walls x = 0 and x = 0.3 of a slot, six grid steps apart, their normals oriented
        // alike: a fit over 32δ that took both would sit in the slot's middle.
        let (mut clean, mut noisy, mut nrm) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..61 {
            for j in 0..61 {
                let (y, z) = (i as f32 * 0.05 - 1.5, j as f32 * 0.05 - 1.5);
                for (k, x) in [0.0, 0.3].into_iter().enumerate() {
                    clean.push(Vec3::new(x, y, z));
                    noisy.push(Vec3::new(x + 0.02 * h(i + 70 * k as i32, j), y, z));
                    nrm.push(Vec3::X);
                }
            }
        }
        let d = delta(&clean, &KdTree::new(&clean));
        let band = vec![true; clean.len()];
        let out = refit_guided_by_clean(&noisy, &clean, &nrm, &band, d);
        for (i, o) in out.iter().enumerate().step_by(37) {
            let x = o.expect("refit").position;
            assert!((x.x - clean[i].x).abs() < 0.01, "{x} from {}", clean[i]);
        }
    }
}
