//! Reconstruction metrics (thesis §6.2): distance to mesh (D2M), Hausdorff and Chamfer distance.

use glam::Vec3;
use rand::seq::index::sample;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::mesh::MeshIndex;
use crate::core::sampling::sample_uniform;
use crate::core::seed::run_rng;
use crate::core::spatial::KdTree;

/// Summary statistics of a set of distances (input units).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Stats {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

impl Stats {
    /// Statistics of `v`; all zero when empty.
    pub fn of(v: &[f32]) -> Self {
        if v.is_empty() {
            return Self {
                min: 0.0,
                max: 0.0,
                mean: 0.0,
                std: 0.0,
            };
        }
        let n = v.len() as f64;
        let mean = v.iter().map(|x| *x as f64).sum::<f64>() / n;
        let var = v.iter().map(|x| (*x as f64 - mean).powi(2)).sum::<f64>() / n;
        let min = v.iter().copied().fold(f32::INFINITY, f32::min) as f64;
        let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        Self {
            min,
            max,
            mean,
            std: var.sqrt(),
        }
    }
}

/// The §6.2 report: D2M of every input point, HD and CD from N samples per surface.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Distance of every point to the reference mesh.
    pub d2m: Stats,
    /// Hausdorff distance: the larger one-way maximum.
    pub hd: f64,
    /// Chamfer distance: the mean of the two one-way means.
    pub cd: f64,
    /// Samples per surface used for HD and CD.
    pub n_samples: usize,
}

/// Distance of each point to the mesh.
pub fn d2m(points: &[Vec3], mesh: &MeshIndex) -> Vec<f32> {
    points
        .par_iter()
        .map(|p| mesh.closest(*p).distance)
        .collect()
}

/// One-way nearest distances from `a` to `b`, dropping pairs farther than `cutoff`.
fn one_way(a: &[Vec3], b: &KdTree, cutoff: f32) -> Vec<f32> {
    a.par_iter()
        .filter_map(|p| {
            b.knn(*p, 1)
                .first()
                .map(|r| r.1.sqrt())
                .filter(|d| *d <= cutoff)
        })
        .collect()
}

/// Evaluates `points` against the reference: N = reference vertex count; the points are
/// subsampled to N (seeded) if more, the reference is sampled by area with N points, and
/// pairs beyond 5% of the reference bounding-box diagonal are discarded.
pub fn evaluate(points: &[Vec3], reference: &MeshIndex, seed: u64) -> Report {
    let n = reference.mesh().vertices.len().max(1);
    let cloud: Vec<Vec3> = if points.len() > n {
        let mut idx = sample(&mut run_rng(seed), points.len(), n).into_vec();
        idx.sort_unstable();
        idx.into_iter().map(|i| points[i]).collect()
    } else {
        points.to_vec()
    };
    evaluate_samples(points, &cloud, reference, seed)
}

/// Like [`evaluate`] with the HD/CD samples of the evaluated surface given.
pub fn evaluate_samples(
    points: &[Vec3],
    samples: &[Vec3],
    reference: &MeshIndex,
    seed: u64,
) -> Report {
    let n = reference.mesh().vertices.len().max(1);
    let refs = sample_uniform(reference.mesh(), n, seed ^ 0xe7a1).positions;
    let cutoff = 0.05 * reference.mesh().diagonal();
    let ab = one_way(samples, &KdTree::new(&refs), cutoff);
    let ba = one_way(&refs, &KdTree::new(samples), cutoff);
    let (sa, sb) = (Stats::of(&ab), Stats::of(&ba));
    Report {
        d2m: Stats::of(&d2m(points, reference)),
        hd: sa.max.max(sb.max),
        cd: 0.5 * (sa.mean + sb.mean),
        n_samples: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;

    #[test]
    fn d2m_of_an_offset_sphere_is_the_offset() {
        let idx = MeshIndex::new(shapes::icosphere(1.0, 5)).unwrap();
        let pts: Vec<Vec3> = sample_uniform(idx.mesh(), 5000, 2)
            .positions
            .iter()
            .map(|p| p.normalize() * 1.01)
            .collect();
        let r = evaluate(&pts, &idx, 1);
        assert!((r.d2m.mean - 0.01).abs() < 0.002, "{r:?}");
        assert!(r.d2m.std < 0.002);
        assert!(r.hd >= r.cd && r.cd > 0.0);
        let exact = evaluate(&sample_uniform(idx.mesh(), 20_000, 3).positions, &idx, 1);
        assert!(exact.d2m.max < 1e-4 && exact.cd < r.cd);
    }

    #[test]
    fn pairs_beyond_the_cutoff_are_discarded() {
        let idx = MeshIndex::new(shapes::cube(1.0)).unwrap();
        let mut pts = sample_uniform(idx.mesh(), 8, 1).positions;
        pts.push(Vec3::splat(50.0));
        let r = evaluate(&pts, &idx, 1);
        assert!(r.hd < 0.05 * idx.mesh().diagonal() as f64 + 1e-6);
        assert!(r.d2m.max > 40.0);
    }
}
