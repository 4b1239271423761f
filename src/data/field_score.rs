//! Scores of a sharpness field against exact ground truth, DEF-style (Matveev et al. 2022):
//! detection at s ≥ 0.75 (d < 1δ), RMSE of min(d, 4δ) in δ, and the SSE ratio against the
//! all-zero field. Sharp points at concave edges (valleys) are also scored apart.

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::spatial::KdTree;

/// Sharp when s ≥ this, i.e. within 1δ of a curve under s = max(0, 1 − d/(4δ)).
pub const SHARP: f32 = 0.75;

/// One field's scores on one cloud.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct Score {
    /// Share of truly sharp points (d < 1δ) the field calls sharp.
    pub recall: f64,
    /// Share of the other points the field calls sharp.
    pub fpr: f64,
    /// RMSE of min(d, 4δ), in δ (4 × the RMSE of s).
    pub rmse: f64,
    /// Σ(s − s_gt)² / Σ s_gt² (1 = the all-zero field); 0 when the truth is all zero.
    pub sse_ratio: f64,
    /// Points scored.
    pub points: usize,
    /// Truly sharp points among them.
    pub sharp: usize,
    /// Recall on the truly sharp points at concave edges (valleys).
    pub recall_concave: f64,
    /// Truly sharp points at concave edges.
    pub sharp_concave: usize,
}

impl Score {
    /// Scores `pred` against `truth` (both sharpness in [0, 1], same length).
    pub fn of(pred: &[f32], truth: &[f32]) -> Self {
        Self::split(pred, truth, &[])
    }

    /// As [`Score::of`], with recall also on the points `concave` marks (empty: none).
    pub fn split(pred: &[f32], truth: &[f32], concave: &[bool]) -> Self {
        let (mut tp, mut fp, mut pos, mut sse, mut zero) = (0usize, 0usize, 0usize, 0f64, 0f64);
        let (mut tp_c, mut pos_c) = (0usize, 0usize);
        for (i, (&p, &t)) in pred.iter().zip(truth).enumerate() {
            let sharp = t >= SHARP;
            let valley = sharp && concave.get(i).copied().unwrap_or(false);
            pos += sharp as usize;
            pos_c += valley as usize;
            if p >= SHARP {
                if sharp {
                    tp += 1;
                    tp_c += valley as usize;
                } else {
                    fp += 1;
                }
            }
            sse += ((p - t) as f64).powi(2);
            zero += (t as f64).powi(2);
        }
        let n = pred.len().min(truth.len());
        let neg = n - pos;
        Self {
            recall: if pos > 0 { tp as f64 / pos as f64 } else { 0.0 },
            fpr: if neg > 0 { fp as f64 / neg as f64 } else { 0.0 },
            rmse: 4.0 * (sse / n.max(1) as f64).sqrt(),
            sse_ratio: if zero > 0.0 { sse / zero } else { 0.0 },
            points: n,
            sharp: pos,
            recall_concave: if pos_c > 0 {
                tp_c as f64 / pos_c as f64
            } else {
                0.0
            },
            sharp_concave: pos_c,
        }
    }

    /// The mean of each score over `scores` (points and sharp are summed); shapes without a
    /// sharp point count for FPR and RMSE only.
    pub fn mean(scores: &[Score]) -> Self {
        let n = scores.len().max(1) as f64;
        let with = scores.iter().filter(|s| s.sharp > 0).count().max(1) as f64;
        Self {
            recall: scores
                .iter()
                .filter(|s| s.sharp > 0)
                .map(|s| s.recall)
                .sum::<f64>()
                / with,
            fpr: scores.iter().map(|s| s.fpr).sum::<f64>() / n,
            rmse: scores.iter().map(|s| s.rmse).sum::<f64>() / n,
            sse_ratio: scores
                .iter()
                .filter(|s| s.sharp > 0)
                .map(|s| s.sse_ratio)
                .sum::<f64>()
                / with,
            points: scores.iter().map(|s| s.points).sum(),
            sharp: scores.iter().map(|s| s.sharp).sum(),
            recall_concave: scores
                .iter()
                .filter(|s| s.sharp_concave > 0)
                .map(|s| s.recall_concave)
                .sum::<f64>()
                / scores.iter().filter(|s| s.sharp_concave > 0).count().max(1) as f64,
            sharp_concave: scores.iter().map(|s| s.sharp_concave).sum(),
        }
    }
}

/// Marks the points of a clean sample that lie in a valley: the centroid of their neighbours
/// within `radius` (input units) is above their tangent plane (`normals` point outward).
pub fn concave(positions: &[Vec3], normals: &[Vec3], tree: &KdTree, radius: f32) -> Vec<bool> {
    positions
        .par_iter()
        .zip(normals)
        .map_init(Vec::new, |idx, (&p, &n)| {
            tree.within_into(p, radius, idx);
            let c = idx
                .iter()
                .fold(Vec3::ZERO, |a, &j| a + positions[j as usize])
                / idx.len().max(1) as f32;
            !idx.is_empty() && (c - p).dot(n) > 0.0
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_truth_scores_perfectly_and_zeros_score_one() {
        let t = [1.0, 0.8, 0.5, 0.0, 0.0, 0.9];
        let s = Score::of(&t, &t);
        assert_eq!((s.recall, s.fpr, s.rmse, s.sse_ratio), (1.0, 0.0, 0.0, 0.0));
        assert_eq!((s.points, s.sharp), (6, 3));
        let z = Score::of(&[0.0; 6], &t);
        assert_eq!((z.recall, z.fpr), (0.0, 0.0));
        assert!((z.sse_ratio - 1.0).abs() < 1e-12);
    }

    #[test]
    fn detections_split_into_hits_and_false_alarms() {
        // Truth: two sharp points, two not; the field finds one and fires on one.
        let s = Score::of(&[0.9, 0.1, 0.8, 0.0], &[1.0, 0.76, 0.2, 0.0]);
        assert_eq!((s.recall, s.fpr), (0.5, 0.5));
        // RMSE in δ is 4 × the RMSE of s.
        let e = ((0.01 + 0.4356 + 0.36 + 0.0) / 4.0f64).sqrt() * 4.0;
        assert!((s.rmse - e).abs() < 1e-6, "{}", s.rmse);
    }

    #[test]
    fn valleys_of_a_v_are_concave_and_ridges_of_a_roof_are_not() {
        // A 90° crease along y: z = |x| opens up (a valley), z = -|x| is a roof.
        let mut pts = Vec::new();
        for i in -20..=20 {
            for j in -5..=5 {
                pts.push(Vec3::new(
                    i as f32 * 0.1,
                    j as f32 * 0.1,
                    (i as f32 * 0.1).abs(),
                ));
            }
        }
        let up: Vec<Vec3> = pts
            .iter()
            .map(|p| Vec3::new(-p.x.signum(), 0.0, 1.0).normalize())
            .collect();
        let tree = KdTree::new(&pts);
        let v = concave(&pts, &up, &tree, 0.35);
        let on_crease = |k: usize| pts[k].x.abs() < 0.15 && pts[k].y.abs() < 0.3;
        assert!((0..pts.len()).filter(|&k| on_crease(k)).all(|k| v[k]));
        let roof: Vec<Vec3> = pts.iter().map(|p| Vec3::new(p.x, p.y, -p.z)).collect();
        let down: Vec<Vec3> = up.iter().map(|n| Vec3::new(-n.x, n.y, n.z)).collect();
        let tree = KdTree::new(&roof);
        let r = concave(&roof, &down, &tree, 0.35);
        assert!((0..pts.len()).filter(|&k| on_crease(k)).all(|k| !r[k]));
    }

    #[test]
    fn concave_recall_counts_only_marked_sharp_points() {
        let s = Score::split(
            &[0.9, 0.1, 0.8, 0.0],
            &[1.0, 0.9, 0.9, 0.0],
            &[false, true, true, true],
        );
        assert_eq!((s.sharp_concave, s.recall_concave), (2, 0.5));
        assert_eq!(Score::of(&[0.9], &[1.0]).sharp_concave, 0);
    }

    #[test]
    fn the_mean_skips_recall_of_shapes_without_edges() {
        let a = Score::of(&[1.0, 0.0], &[1.0, 0.0]);
        let b = Score::of(&[0.8, 0.0], &[0.0, 0.0]);
        let m = Score::mean(&[a, b]);
        assert_eq!(m.recall, 1.0);
        assert_eq!(m.fpr, 0.25);
    }
}
