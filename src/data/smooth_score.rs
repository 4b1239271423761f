//! Smoothing scores against exact feature curves (issue #14): D2M split by how far each
//! point's clean sample lies from a sharp curve, and how well placed edge points sit on the
//! curves. Lengths are reported in δ of the clean samples.

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::mesh::MeshIndex;
use crate::core::spatial::KdTree;
use crate::data::curves::CurveIndex;
use crate::data::eval::d2m;

/// Bounds of the distance-to-curve bins, in δ: within 2δ, 2–6δ, beyond.
pub const BINS: [f32; 4] = [0.0, 2.0, 6.0, f32::INFINITY];

/// Radius within which a curve counts as covered by a placed point, in δ.
pub const COVER_RADIUS: f32 = 1.0;

/// D2M of a group of points, in δ.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Bin {
    /// Lower bound of the clean samples' distance to the nearest sharp curve, δ.
    pub from: f32,
    /// Upper bound (null when unbounded), δ.
    pub to: Option<f32>,
    /// Points in the bin.
    pub count: usize,
    /// Mean D2M, δ.
    pub d2m_mean: f64,
    /// Largest D2M, δ.
    pub d2m_max: f64,
}

/// Points placed on the edges (those after the moved input points).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EdgePoints {
    /// Number of placed points.
    pub count: usize,
    /// Mean distance to the nearest true sharp curve, δ (0 when none were placed).
    pub distance_mean: f64,
    /// Largest distance to a true sharp curve, δ.
    pub distance_max: f64,
    /// Share of the true curves' length within 1δ of a placed point.
    pub coverage: f64,
}

/// The whole score of one smoothed cloud.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SmoothScore {
    /// δ of the clean samples (input units): every length here is in multiples of it.
    pub delta_clean: f32,
    /// Every moved input point.
    pub all: Bin,
    /// The moved points by their clean sample's distance to the nearest sharp curve.
    pub bins: Vec<Bin>,
    /// The placed edge points.
    pub edge_points: EdgePoints,
    /// Total length of the true sharp curves, δ.
    pub curve_length: f64,
}

fn bin(from: f32, to: f32, errs: impl Iterator<Item = f32>) -> Bin {
    let (mut n, mut sum, mut max) = (0usize, 0.0f64, 0.0f64);
    for e in errs {
        n += 1;
        sum += e as f64;
        max = max.max(e as f64);
    }
    Bin {
        from,
        to: to.is_finite().then_some(to),
        count: n,
        d2m_mean: if n > 0 { sum / n as f64 } else { 0.0 },
        d2m_max: max,
    }
}

/// Scores `out` (the moved copies of `clean`, in the same order, then any placed edge points)
/// against the mesh and its sharp curves; `delta` is the clean samples' δ (input units).
/// `None` when `out` holds fewer points than `clean`.
pub fn score(
    clean: &[Vec3],
    out: &[Vec3],
    mesh: &MeshIndex,
    curves: &CurveIndex,
    delta: f32,
) -> Option<SmoothScore> {
    let n = clean.len();
    if out.len() < n || delta <= 0.0 {
        return None;
    }
    let reach = BINS[BINS.len() - 2] * delta;
    let to_curve: Vec<f32> = clean
        .par_iter()
        .map_init(Vec::new, |buf, p| {
            curves.distance_within(*p, reach, buf) / delta
        })
        .collect();
    let err: Vec<f32> = d2m(&out[..n], mesh).iter().map(|e| e / delta).collect();
    let bins = BINS
        .windows(2)
        .map(|w| {
            bin(
                w[0],
                w[1],
                (0..n)
                    .filter(|&i| {
                        to_curve[i] >= w[0] && (to_curve[i] < w[1] || w[1] == f32::INFINITY)
                    })
                    .map(|i| err[i]),
            )
        })
        .collect();
    let placed = &out[n..];
    let far = mesh.mesh().diagonal();
    let dist: Vec<f32> = placed
        .par_iter()
        .map_init(Vec::new, |buf, p| {
            curves.distance_within(*p, far, buf).min(far) / delta
        })
        .collect();
    let coverage = if placed.is_empty() || curves.segments().is_empty() {
        0.0
    } else {
        let tree = KdTree::new(placed);
        let samples = curves.samples(0.25 * delta);
        let r2 = (COVER_RADIUS * delta).powi(2);
        let covered: f64 = samples
            .par_iter()
            .filter(|(q, _)| tree.knn(*q, 1).first().is_some_and(|x| x.1 <= r2))
            .map(|(_, len)| *len as f64)
            .sum();
        covered / curves.length().max(f32::MIN_POSITIVE) as f64
    };
    let edges = bin(0.0, f32::INFINITY, dist.iter().copied());
    Some(SmoothScore {
        delta_clean: delta,
        all: bin(0.0, f32::INFINITY, err.iter().copied()),
        bins,
        edge_points: EdgePoints {
            count: placed.len(),
            distance_mean: edges.d2m_mean,
            distance_max: edges.d2m_max,
            coverage,
        },
        curve_length: (curves.length() / delta) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;

    /// A unit cube's 12 edges.
    fn cube_edges() -> CurveIndex {
        let c = |i: u32| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32);
        let mut segs = Vec::new();
        for a in 0..8u32 {
            for bit in [1, 2, 4] {
                if a & bit == 0 {
                    segs.push((c(a), c(a | bit)));
                }
            }
        }
        CurveIndex::new(segs)
    }

    #[test]
    fn points_pushed_off_near_edges_show_up_in_the_near_bin_only() {
        let idx = MeshIndex::new(shapes::cube(0.5)).unwrap();
        let curves = cube_edges();
        // shapes::cube(0.5) spans [-0.5, 0.5]³.
        let shift = Vec3::splat(-0.5);
        let curves = CurveIndex::new(
            curves
                .segments()
                .iter()
                .map(|(a, b)| (*a + shift, *b + shift))
                .collect(),
        );
        let clean = sample_uniform(idx.mesh(), 20_000, 1);
        let delta = 0.01;
        let mut out = clean.positions.clone();
        let mut buf = Vec::new();
        let nrm = clean.normals.as_ref().unwrap();
        for (i, p) in out.iter_mut().enumerate() {
            if curves.distance_within(clean.positions[i], 2.0 * delta, &mut buf) < 2.0 * delta {
                *p += nrm[i] * 0.5 * delta;
            }
        }
        // Two placed points: one on an edge, one 3δ off it.
        out.push(shift);
        out.push(shift + Vec3::new(0.5, 0.0, 3.0 * delta));
        let s = score(&clean.positions, &out, &idx, &curves, delta).unwrap();
        assert!((s.bins[0].d2m_mean - 0.5).abs() < 0.01, "{:?}", s.bins[0]);
        assert!(
            s.bins[1].d2m_max < 1e-3 && s.bins[2].d2m_max < 1e-3,
            "{s:?}"
        );
        assert_eq!(s.all.count, clean.len());
        assert_eq!(s.bins.iter().map(|b| b.count).sum::<usize>(), clean.len());
        assert_eq!(s.edge_points.count, 2);
        assert!((s.edge_points.distance_mean - 1.5).abs() < 0.01, "{s:?}");
        assert!((s.edge_points.distance_max - 3.0).abs() < 0.01);
        // One point on a corner covers 1δ of each of 3 edges out of 12 unit edges.
        let want = 3.0 * delta as f64 / 12.0;
        assert!((s.edge_points.coverage - want).abs() < 0.3 * want, "{s:?}");
        assert!(score(&clean.positions, &out[..10], &idx, &curves, delta).is_none());
    }
}
