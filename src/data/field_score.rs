//! Scores of a sharpness field against exact ground truth, DEF-style (Matveev et al. 2022):
//! detection at s ≥ 0.75 (d < 1δ), RMSE of min(d, 4δ) in δ, and the SSE ratio against the
//! all-zero field.

use serde::Serialize;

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
}

impl Score {
    /// Scores `pred` against `truth` (both sharpness in [0, 1], same length).
    pub fn of(pred: &[f32], truth: &[f32]) -> Self {
        let (mut tp, mut fp, mut pos, mut sse, mut zero) = (0usize, 0usize, 0usize, 0f64, 0f64);
        for (&p, &t) in pred.iter().zip(truth) {
            let sharp = t >= SHARP;
            pos += sharp as usize;
            if p >= SHARP {
                if sharp {
                    tp += 1;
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
        }
    }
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
    fn the_mean_skips_recall_of_shapes_without_edges() {
        let a = Score::of(&[1.0, 0.0], &[1.0, 0.0]);
        let b = Score::of(&[0.8, 0.0], &[0.0, 0.0]);
        let m = Score::mean(&[a, b]);
        assert_eq!(m.recall, 1.0);
        assert_eq!(m.fpr, 0.25);
    }
}
