//! Virtual range scans of a mesh: rays from a few viewpoints, first hits only, so occluded
//! parts are missing and density falls with distance and incidence as on a real scanner.

use glam::Vec3;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use crate::core::cloud::PointCloud;
use crate::core::mesh::MeshIndex;
use crate::core::sampling::random_unit;
use crate::core::seed::{point_rng, run_rng};

/// Viewpoints sit this many bounding radii from the centre.
const DISTANCE: f32 = 3.0;
/// Returns at a grazing angle (|cos| below this) are lost, as a scanner loses them.
const MIN_COS: f32 = 0.1;
/// Rays cast per batch and view (batches run in parallel; the result does not depend on it).
const BATCH: usize = 4096;
/// Give up on a view after this many rays per requested point.
const MAX_RAYS_PER_POINT: usize = 40;

/// A scan: the hit points with their face normals (toward the viewer) and each point's unit
/// ray direction, for noise along the view ray.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Hits, in view order, with face normals.
    pub cloud: PointCloud,
    /// Unit direction of the ray that made each point.
    pub rays: Vec<Vec3>,
}

/// About `points` first hits of rays from `views` viewpoints on a sphere `DISTANCE` bounding
/// radii out (random directions from `seed`), each view taking an equal share; rays are
/// uniform in solid angle over the cone that holds the bounding sphere. Fewer points come back
/// when the mesh fills little of the cone.
pub fn virtual_scan(mesh: &MeshIndex, points: usize, views: usize, seed: u64) -> Scan {
    let m = mesh.mesh();
    let (lo, hi) = m.vertices.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-12);
    let views = views.max(1);
    let mut rng = run_rng(seed ^ 0x5ca7);
    let (mut pos, mut nrm, mut rays) = (Vec::new(), Vec::new(), Vec::new());
    for v in 0..views {
        let eye = centre + random_unit(&mut rng) * (DISTANCE * radius);
        let axis = (centre - eye).normalize();
        let (t1, t2) = axis.any_orthonormal_pair();
        // Half-angle of the cone that just holds the bounding sphere.
        let cos_max = (1.0 - 1.0 / (DISTANCE * DISTANCE)).sqrt();
        let quota = points / views + usize::from(v < points % views);
        let (mut got, mut cast) = (0usize, 0usize);
        while got < quota && cast < quota.max(1) * MAX_RAYS_PER_POINT {
            let first = cast;
            let hits: Vec<(Vec3, Vec3, Vec3)> = (first..first + BATCH)
                .into_par_iter()
                .filter_map(|i| {
                    let mut r =
                        point_rng(seed ^ (v as u64 + 1).wrapping_mul(0x9e37_79b9), i as u64);
                    // Uniform in solid angle: cos θ uniform in [cos_max, 1].
                    let c = 1.0 - r.random::<f32>() * (1.0 - cos_max);
                    let s = (1.0 - c * c).max(0.0).sqrt();
                    let phi = r.random::<f32>() * std::f32::consts::TAU;
                    let dir = axis * c + (t1 * phi.cos() + t2 * phi.sin()) * s;
                    let hit = mesh.raycast_two_sided(eye, dir, 2.0 * DISTANCE * radius)?;
                    if hit.t <= 0.0 {
                        return None;
                    }
                    let mut n = m.face_normal(hit.face as usize);
                    let cos = n.dot(dir);
                    if cos.abs() < MIN_COS {
                        return None;
                    }
                    if cos > 0.0 {
                        n = -n;
                    }
                    Some((eye + dir * hit.t, n, dir))
                })
                .collect();
            cast += BATCH;
            for (p, n, d) in hits.into_iter().take(quota - got) {
                pos.push(p);
                nrm.push(n);
                rays.push(d);
                got += 1;
            }
        }
    }
    let mut cloud = PointCloud::from_positions(pos);
    cloud.normals = Some(nrm);
    Scan { cloud, rays }
}

/// Moves every point along its ray by Gaussian noise of standard deviation `sigma`.
pub fn add_ray_noise(cloud: &mut PointCloud, rays: &[Vec3], sigma: f32, seed: u64) {
    if sigma <= 0.0 {
        return;
    }
    let Ok(dist) = Normal::new(0.0f32, sigma) else {
        return;
    };
    let mut rng = run_rng(seed ^ 0x7a15);
    for (p, d) in cloud.positions.iter_mut().zip(rays) {
        *p += *d * dist.sample(&mut rng);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;

    #[test]
    fn a_scan_of_a_cube_lies_on_it_faces_its_viewers_and_is_seeded() {
        let idx = MeshIndex::new(shapes::cube(1.0)).unwrap();
        let a = virtual_scan(&idx, 3000, 4, 9);
        assert_eq!(a, virtual_scan(&idx, 3000, 4, 9));
        assert_eq!(a.cloud.len(), 3000);
        let n = a.cloud.normals.as_ref().unwrap();
        for ((p, n), d) in a.cloud.positions.iter().zip(n).zip(&a.rays) {
            assert!((p.abs().max_element() - 1.0).abs() < 1e-4, "{p}");
            assert!(n.dot(*d) < 0.0, "a normal faces away from its viewer");
        }
    }

    #[test]
    fn one_view_leaves_the_far_side_of_a_sphere_empty() {
        let idx = MeshIndex::new(shapes::icosphere(1.0, 4)).unwrap();
        let s = virtual_scan(&idx, 2000, 1, 3);
        // The eye is at 3 radii: what it sees is a cap facing it, never the back half.
        let view = -s.rays.iter().fold(Vec3::ZERO, |a, d| a + *d).normalize();
        assert!(s.cloud.positions.iter().all(|p| p.dot(view) > 0.0));
    }

    #[test]
    fn density_falls_with_incidence() {
        // Seen from one eye, a sphere's points crowd where it faces the eye.
        let idx = MeshIndex::new(shapes::icosphere(1.0, 4)).unwrap();
        let s = virtual_scan(&idx, 4000, 1, 5);
        let view = -s.rays.iter().fold(Vec3::ZERO, |a, d| a + *d).normalize();
        let (mut head_on, mut oblique) = (0, 0);
        for p in &s.cloud.positions {
            let c = p.normalize().dot(view);
            // Zones of equal area: cos in [0.8, 1] and [0.4, 0.6].
            head_on += (c >= 0.8) as usize;
            oblique += (0.4..0.6).contains(&c) as usize;
        }
        assert!(
            head_on as f32 > 2.0 * oblique as f32,
            "{head_on} vs {oblique}"
        );
    }

    #[test]
    fn ray_noise_moves_points_along_their_rays_only() {
        let idx = MeshIndex::new(shapes::cube(1.0)).unwrap();
        let s = virtual_scan(&idx, 500, 2, 1);
        let mut c = s.cloud.clone();
        add_ray_noise(&mut c, &s.rays, 0.05, 2);
        let mut moved = 0;
        for ((a, b), d) in s.cloud.positions.iter().zip(&c.positions).zip(&s.rays) {
            let m = *b - *a;
            assert!(m.cross(*d).length() < 1e-5);
            moved += (m.length() > 1e-6) as usize;
        }
        assert!(moved > 450);
    }
}
