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
    // The throw at the smallest radius keeps nearly every candidate and is the dearest; it is
    // needed only when no larger radius gives n.
    let mut best = None;
    for _ in 0..12 {
        let mid = 0.5 * (lo + hi);
        let kept = dart_throw(cand, mid);
        if kept.len() >= n {
            lo = mid;
            let done = kept.len() <= n + n / 33;
            best = Some(kept);
            if done {
                break;
            }
        } else {
            hi = mid;
        }
    }
    let mut best = best.unwrap_or_else(|| dart_throw(cand, lo));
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

/// A uniformly random unit vector (rejection from the cube).
pub fn random_unit(rng: &mut impl Rng) -> Vec3 {
    loop {
        let v = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if (1e-3..=1.0).contains(&v.length_squared()) {
            return v.normalize();
        }
    }
}

/// Keeps each point with probability 1 − `jitter`·(½ + ½ sin(2π u·p/λ + φ)): a smooth density
/// ramp (a plane wave of random direction u, wavelength λ of ¼–1 bounding-box diagonal), as a
/// scanner's density drifts over a part. `jitter` in [0, 1); keeps about 1 − jitter/2 of the points.
pub fn thin_by_density(cloud: &PointCloud, jitter: f32, seed: u64) -> PointCloud {
    if jitter <= 0.0 || cloud.is_empty() {
        return cloud.clone();
    }
    let mut rng = run_rng(seed ^ 0xd3e5);
    let (lo, hi) = cloud.positions.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let diag = (hi - lo).length().max(1e-12);
    let u = random_unit(&mut rng);
    let wavelength = diag * rng.random_range(0.25f32..1.0);
    let phase = rng.random_range(0.0..std::f32::consts::TAU);
    let j = jitter.min(0.99);
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            let w = 0.5
                + 0.5
                    * (std::f32::consts::TAU * u.dot(cloud.positions[i]) / wavelength + phase)
                        .sin();
            rng.random::<f32>() < 1.0 - j * w
        })
        .collect();
    subset(cloud, &keep)
}

/// Moves a `fraction` of the points (seeded choice) off the surface in a random direction by
/// `reach.0`–`reach.1` (input units): a scanner's stray returns. Returns how many moved.
pub fn add_outliers(cloud: &mut PointCloud, fraction: f32, reach: (f32, f32), seed: u64) -> usize {
    let n = cloud.len();
    let k = ((fraction.clamp(0.0, 1.0) * n as f32).round() as usize).min(n);
    if k == 0 || reach.1 <= 0.0 {
        return 0;
    }
    let mut rng = run_rng(seed ^ 0x0a71);
    let pick = rand::seq::index::sample(&mut rng, n, k).into_vec();
    for i in pick {
        let dir = random_unit(&mut rng);
        cloud.positions[i] += dir * rng.random_range(reach.0..=reach.1.max(reach.0));
    }
    k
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

    #[test]
    fn density_thinning_keeps_about_half_the_jitter_and_is_seeded() {
        let m = shapes::cube(1.0);
        let a = sample_uniform(&m, 20_000, 3);
        let t = thin_by_density(&a, 0.6, 9);
        assert_eq!(t, thin_by_density(&a, 0.6, 9));
        let kept = t.len() as f32 / a.len() as f32;
        // 1 − 0.6/2 = 0.7 on average over a plane wave; a part holds only some periods.
        assert!((0.45..0.95).contains(&kept), "{kept}");
        assert_eq!(thin_by_density(&a, 0.0, 9).len(), a.len());
    }

    #[test]
    fn outliers_move_the_requested_share_by_the_requested_reach() {
        let m = shapes::cube(1.0);
        let mut a = sample_uniform(&m, 10_000, 4);
        let before = a.positions.clone();
        assert_eq!(add_outliers(&mut a, 0.02, (0.1, 0.3), 5), 200);
        let moved: Vec<f32> = before
            .iter()
            .zip(&a.positions)
            .map(|(p, q)| p.distance(*q))
            .filter(|d| *d > 0.0)
            .collect();
        assert_eq!(moved.len(), 200);
        assert!(moved.iter().all(|d| (0.0999..=0.3001).contains(d)));
    }
}
