//! Seeded surface sampling of meshes: area-uniform and Poisson-disk, with face normals.

use rustc_hash::FxHashMap as HashMap;

use glam::Vec3;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::core::cloud::PointCloud;
use crate::core::mesh::TriMesh;
use crate::core::seed::run_rng;

/// How to place samples on the surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum SampleMethod {
    /// Independent samples with density proportional to area.
    #[default]
    Uniform,
    /// Blue-noise samples no closer than a radius chosen to give about the requested count.
    Poisson,
}

/// `n` samples of `mesh` by `method`, reproducible from `seed`.
pub fn sample_mesh(mesh: &TriMesh, n: usize, seed: u64, method: SampleMethod) -> PointCloud {
    match method {
        SampleMethod::Uniform => sample_uniform(mesh, n, seed),
        SampleMethod::Poisson => sample_poisson(mesh, n, seed),
    }
}

/// `n` area-uniform samples with face normals, reproducible from `seed`.
pub fn sample_uniform(mesh: &TriMesh, n: usize, seed: u64) -> PointCloud {
    let mut cdf = Vec::with_capacity(mesh.faces.len());
    let mut acc = 0f64;
    for f in 0..mesh.faces.len() {
        acc += mesh.face_area(f) as f64;
        cdf.push(acc);
    }
    let mut rng = run_rng(seed);
    let mut pos = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    if acc <= 0.0 {
        return PointCloud::from_positions(pos);
    }
    for _ in 0..n {
        let x = rng.random::<f64>() * acc;
        let f = cdf.partition_point(|c| *c <= x).min(cdf.len() - 1);
        let [a, b, c] = mesh.corners(f);
        let (r1, r2) = (rng.random::<f32>().sqrt(), rng.random::<f32>());
        pos.push(a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2));
        nrm.push(mesh.face_normal(f));
    }
    let mut cloud = PointCloud::from_positions(pos);
    cloud.normals = Some(nrm);
    cloud
}

/// About `n` Poisson-disk samples: dart throwing over 8n area-uniform candidates, with the
/// disk radius tuned by bisection so the count lands within 3% of `n` (excess dropped at random).
pub fn sample_poisson(mesh: &TriMesh, n: usize, seed: u64) -> PointCloud {
    let cand = sample_uniform(mesh, n.saturating_mul(8).max(64), seed);
    let keep = poisson_select(&cand.positions, mesh.area(), n, seed);
    subset(&cand, &keep)
}

/// The points of `cloud` at `idx` (positions and normals).
pub fn subset(cloud: &PointCloud, idx: &[usize]) -> PointCloud {
    let mut out = PointCloud::from_positions(idx.iter().map(|&i| cloud.positions[i]).collect());
    out.normals = cloud
        .normals
        .as_ref()
        .map(|nr| idx.iter().map(|&i| nr[i]).collect());
    out
}

/// Indices (ascending) of about `n` candidates, in random order on a surface of `area`, that
/// form a Poisson-disk set.
pub fn poisson_select(cand: &[Vec3], area: f64, n: usize, seed: u64) -> Vec<usize> {
    let area = area.max(1e-30);
    // Densest packing: each disk of radius r/2 covers ~ (√3/2) r² of area.
    let r0 = (area / (n.max(1) as f64 * 3f64.sqrt() / 2.0)).sqrt() as f32;
    let (mut lo, mut hi) = (r0 * 0.3, r0 * 1.2);
    let mut best = dart_throw(cand, lo);
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        let kept = dart_throw(cand, mid);
        if kept.len() >= n {
            lo = mid;
            best = kept;
            if best.len() <= n + n / 33 {
                break;
            }
        } else {
            hi = mid;
        }
    }
    let mut rng = run_rng(seed ^ 0x5eed);
    if best.len() > n {
        best.shuffle(&mut rng);
        best.truncate(n);
    }
    best.sort_unstable();
    best
}

fn dart_throw(points: &[Vec3], r: f32) -> Vec<usize> {
    let cell = r.max(1e-30);
    let key = |p: Vec3| {
        (
            (p.x / cell).floor() as i64,
            (p.y / cell).floor() as i64,
            (p.z / cell).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::default();
    let mut kept = Vec::new();
    let r2 = r * r;
    // Candidates are already in random order, so scanning them in order is a random dart order.
    'next: for (i, &p) in points.iter().enumerate() {
        let (kx, ky, kz) = key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = grid.get(&(kx + dx, ky + dy, kz + dz)) {
                        if v.iter().any(|&j| points[j].distance_squared(p) < r2) {
                            continue 'next;
                        }
                    }
                }
            }
        }
        grid.entry((kx, ky, kz)).or_default().push(i);
        kept.push(i);
    }
    kept
}

/// Moves every point along its normal by Gaussian noise of standard deviation `sigma`.
pub fn add_normal_noise(cloud: &mut PointCloud, sigma: f32, seed: u64) {
    let Some(nrm) = &cloud.normals else { return };
    if sigma <= 0.0 {
        return;
    }
    let Ok(dist) = Normal::new(0.0f32, sigma) else {
        return;
    };
    let mut rng = run_rng(seed ^ 0x0153);
    for (p, n) in cloud.positions.iter_mut().zip(nrm) {
        *p += *n * dist.sample(&mut rng);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;
    use crate::core::spatial::KdTree;

    #[test]
    fn uniform_samples_lie_on_the_surface_and_are_seeded() {
        let m = shapes::cube(1.0);
        let a = sample_uniform(&m, 2000, 7);
        assert_eq!(a, sample_uniform(&m, 2000, 7));
        assert_ne!(a, sample_uniform(&m, 2000, 8));
        for p in &a.positions {
            assert!((p.abs().max_element() - 1.0).abs() < 1e-5);
        }
        // Each face gets about a sixth of the samples.
        let top = a.positions.iter().filter(|p| p.z > 0.9999).count();
        assert!((250..420).contains(&top), "{top}");
    }

    #[test]
    fn poisson_samples_are_more_even_than_uniform() {
        let m = shapes::icosphere(1.0, 3);
        let p = sample_poisson(&m, 3000, 1);
        let u = sample_uniform(&m, 3000, 1);
        assert!((2900..=3000).contains(&p.len()), "{}", p.len());
        let min_nn = |c: &PointCloud| {
            let t = KdTree::new(&c.positions);
            c.positions
                .iter()
                .map(|q| t.knn(*q, 2)[1].1.sqrt())
                .fold(f32::MAX, f32::min)
        };
        assert!(min_nn(&p) > 5.0 * min_nn(&u));
    }
}
