//! Radial-grid unfolding on the proxy surface (thesis Algorithm 2): n_i rings × n_j spokes
//! of geodesic radius R, each spoke walked outward and snapped to the surface with MLS.

use glam::{Quat, Vec3};

use crate::core::mls::{Scratch, Surface};

/// Default grid radius R, in δ.
pub const DEFAULT_RADIUS: f32 = 8.0;
/// Default rings n_i and spokes n_j.
pub const DEFAULT_SIZE: usize = 30;

/// Grid shape: radius in input units, ring and spoke counts, and tangent-frame rotation.
#[derive(Debug, Clone, Copy)]
pub struct GridParams {
    /// Geodesic radius R (input units).
    pub radius: f32,
    /// Number of rings n_i (radial divisions).
    pub rings: usize,
    /// Number of spokes n_j (angular divisions).
    pub spokes: usize,
    /// Rotation of the tangent frame about the normal, radians (0 = glam's canonical frame).
    pub angle: f32,
}

impl GridParams {
    /// A 30×30 grid of radius `radius` (input units).
    pub fn new(radius: f32) -> Self {
        Self {
            radius,
            rings: DEFAULT_SIZE,
            spokes: DEFAULT_SIZE,
            angle: 0.0,
        }
    }
}

/// An unfolded grid; entry `i * spokes + j` is ring `i` of spoke `j`.
#[derive(Debug, Clone, Default)]
pub struct RadialGrid {
    /// Centre projected on the surface.
    pub center: Vec3,
    /// Surface normal at the centre.
    pub normal: Vec3,
    /// Interpolated surface attribute at the centre (0 without one).
    pub center_value: f32,
    /// First tangent direction (spoke angle 0).
    pub tangent: Vec3,
    /// Grid points on the surface.
    pub points: Vec<Vec3>,
    /// Surface normals at the grid points.
    pub normals: Vec<Vec3>,
    /// Interpolated surface attribute at the grid points (zeros without one).
    pub values: Vec<f32>,
    /// Rings and spokes.
    pub rings: usize,
    /// Spokes.
    pub spokes: usize,
}

impl RadialGrid {
    /// Signed heights of the grid points above the centre's tangent plane (input units).
    pub fn heights(&self) -> impl Iterator<Item = f32> + '_ {
        self.points
            .iter()
            .map(|p| (*p - self.center).dot(self.normal))
    }

    /// Unsigned angles (radians) between each grid normal and the centre normal.
    pub fn normal_angles(&self) -> impl Iterator<Item = f32> + '_ {
        self.normals
            .iter()
            .map(|n| n.dot(self.normal).clamp(-1.0, 1.0).acos())
    }
}

/// A scratch cache sized for walking spokes: one neighbour fetch serves about r of travel.
pub fn spoke_scratch() -> Scratch {
    Scratch::new(1.0)
}

/// Unfolds a grid around `p` (normal `n`) into `out`, reusing its buffers.
pub fn unfold_into(
    surface: &Surface,
    p: Vec3,
    n: Vec3,
    params: &GridParams,
    s: &mut Scratch,
    out: &mut RadialGrid,
) {
    let (ni, nj) = (params.rings, params.spokes);
    out.rings = ni;
    out.spokes = nj;
    out.points.clear();
    out.points.resize(ni * nj, Vec3::ZERO);
    out.normals.clear();
    out.normals.resize(ni * nj, Vec3::ZERO);
    out.values.clear();
    out.values.resize(ni * nj, 0.0);
    s.invalidate();
    let c = surface.project(p, n, s);
    let (t1, t2) = c.normal.any_orthonormal_pair();
    let (sa, ca) = params.angle.sin_cos();
    let (t1, t2) = (t1 * ca + t2 * sa, t2 * ca - t1 * sa);
    out.center = c.point;
    out.normal = c.normal;
    out.center_value = c.value;
    out.tangent = t1;
    let h = params.radius / ni as f32;
    for j in 0..nj {
        let theta = std::f32::consts::TAU / nj as f32 * (j as f32 + 0.5);
        let mut dir = t1 * theta.cos() + t2 * theta.sin();
        let (mut anchor, mut prev_n) = (c.point, c.normal);
        for i in 0..ni {
            let step = if i == 0 { 0.5 * h } else { h };
            let g = surface.project(anchor + dir * step, prev_n, s);
            // Carry the spoke direction along the bend (the cumulative rigid transform T_i).
            dir = Quat::from_rotation_arc(prev_n, g.normal) * dir;
            dir = (dir - g.normal * dir.dot(g.normal)).normalize_or(dir);
            anchor = g.point;
            prev_n = g.normal;
            let k = i * nj + j;
            out.points[k] = g.point;
            out.normals[k] = g.normal;
            out.values[k] = g.value;
        }
    }
}

/// Unfolds a grid around `p` with normal `n`.
pub fn unfold(surface: &Surface, p: Vec3, n: Vec3, params: &GridParams) -> RadialGrid {
    let mut out = RadialGrid::default();
    unfold_into(surface, p, n, params, &mut spoke_scratch(), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;
    use crate::core::spatial::{delta, KdTree};

    #[test]
    fn on_a_plane_the_grid_is_polar_with_even_ring_spacing() {
        let n = 60;
        let pts: Vec<Vec3> = (0..n * n)
            .map(|i| Vec3::new((i % n) as f32 * 0.1, (i / n) as f32 * 0.1, 0.0))
            .collect();
        let nrm = vec![Vec3::Z; pts.len()];
        let tree = KdTree::new(&pts);
        let s = Surface::new(&pts, &nrm, &tree, 0.3);
        let c = Vec3::new(3.0, 3.0, 0.0);
        let g = unfold(&s, c, Vec3::Z, &GridParams::new(0.8));
        for i in 0..g.rings {
            for j in 0..g.spokes {
                let q = g.points[i * g.spokes + j] - c;
                let want_r = 0.8 / 30.0 * (i as f32 + 0.5);
                assert!(
                    (q.length() - want_r).abs() < 1e-4,
                    "ring {i}: {} vs {want_r}",
                    q.length()
                );
                assert!(q.z.abs() < 1e-5);
                let theta = std::f32::consts::TAU / 30.0 * (j as f32 + 0.5);
                let want = g.tangent * theta.cos() + g.normal.cross(g.tangent) * theta.sin();
                assert!(q.normalize().dot(want) > 0.9999);
            }
        }
    }

    #[test]
    fn on_a_sphere_spokes_follow_geodesics() {
        let mesh = shapes::icosphere(1.0, 5);
        let c = sample_uniform(&mesh, 40_000, 5);
        let nrm = c.normals.clone().unwrap();
        let tree = KdTree::new(&c.positions);
        let d = delta(&c.positions, &tree);
        let s = Surface::new(&c.positions, &nrm, &tree, 3.0 * d);
        let params = GridParams::new(8.0 * d);
        for p in [0usize, 100, 9999] {
            let g = unfold(&s, c.positions[p], nrm[p], &params);
            for i in [4, 15, 29] {
                let want = params.radius / 30.0 * (i as f32 + 0.5);
                for j in 0..30 {
                    let q = g.points[i * 30 + j];
                    let geo = g
                        .center
                        .normalize()
                        .dot(q.normalize())
                        .clamp(-1.0, 1.0)
                        .acos();
                    assert!(
                        (geo - want).abs() / want < 0.02,
                        "point {p} ring {i} spoke {j}: {geo} vs {want}"
                    );
                }
            }
        }
    }
}
