//! Cartesian heightmaps (thesis §3.2.2, §5.2.1): k×k pixels over a side of 2r in the tangent
//! frame of a point. Sparse maps splat scaled neighbour heights with a Gaussian (σ = 5r/k);
//! dense maps ray-cast a mesh both ways along the normal. Occupied pixels hold height/r + 1,
//! so 0 means empty.

use glam::Vec3;
use rand::seq::index::sample;

use crate::core::kernel::exp_neg;
use crate::core::mesh::{Hit, MeshIndex};
use crate::core::seed::point_rng;
use crate::core::spatial::KdTree;

/// Default image side k, in pixels.
pub const DEFAULT_SIZE: usize = 64;
/// Neighbour cap for sharpness heightmaps (§3.2.2).
pub const MAX_NEIGHBOURS_SHARPNESS: usize = 1024;
/// Neighbour cap for sparse super-resolution heightmaps (§5.2.1.1).
pub const MAX_NEIGHBOURS_SPARSE: usize = 100;
/// Gaussian σ in units of r/k (σ = 5r/k).
const SIGMA_PER_PIXEL: f32 = 5.0;
/// Splat support in σ.
const SUPPORT: f32 = 3.0;

/// Heightmap shape: side in pixels, radius r (input units), neighbour cap and seed.
#[derive(Debug, Clone, Copy)]
pub struct HeightmapParams {
    /// Side k in pixels.
    pub size: usize,
    /// Search radius r (input units); the image spans 2r.
    pub radius: f32,
    /// At most this many neighbours are splatted, a seeded random subset.
    pub max_neighbours: usize,
    /// Run seed; each point's subset comes from (seed, point index).
    pub seed: u64,
}

impl HeightmapParams {
    /// 64×64 pixels, radius `radius` (input units), at most `max_neighbours`, seed 0.
    pub fn new(radius: f32, max_neighbours: usize) -> Self {
        Self {
            size: DEFAULT_SIZE,
            radius,
            max_neighbours,
            seed: 0,
        }
    }
}

/// A local frame: origin, unit normal and unit tangent (bitangent = n × t).
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    /// Frame origin.
    pub origin: Vec3,
    /// Unit normal (height axis).
    pub normal: Vec3,
    /// Unit tangent (image column axis).
    pub tangent: Vec3,
}

impl Frame {
    /// The frame at `origin` with normal `n`, its canonical tangent rotated by `angle` radians.
    pub fn new(origin: Vec3, n: Vec3, angle: f32) -> Self {
        let (t1, t2) = n.any_orthonormal_pair();
        let (s, c) = angle.sin_cos();
        Self {
            origin,
            normal: n,
            tangent: t1 * c + t2 * s,
        }
    }

    /// Bitangent n × t (image row axis).
    pub fn bitangent(&self) -> Vec3 {
        self.normal.cross(self.tangent)
    }
}

/// Reusable buffers for sparse heightmaps; one per thread.
#[derive(Default)]
pub struct Scratch {
    idx: Vec<u32>,
    w: Vec<f32>,
    wu: Vec<f32>,
    wv: Vec<f32>,
}

/// Writes the sparse heightmap of point `index` (frame `f`) into `out` (k·k, row-major, row =
/// bitangent axis). `normals`, when given, culls back-facing neighbours.
#[allow(clippy::too_many_arguments)]
pub fn sparse_into(
    positions: &[Vec3],
    normals: Option<&[Vec3]>,
    tree: &KdTree,
    index: usize,
    f: &Frame,
    p: &HeightmapParams,
    s: &mut Scratch,
    out: &mut [f32],
) {
    let k = p.size;
    tree.within_into(f.origin, p.radius, &mut s.idx);
    s.idx.sort_unstable();
    if let Some(nrm) = normals {
        s.idx.retain(|&i| nrm[i as usize].dot(f.normal) >= 0.0);
    }
    if s.idx.len() > p.max_neighbours {
        let mut rng = point_rng(p.seed, index as u64);
        let mut pick: Vec<usize> = sample(&mut rng, s.idx.len(), p.max_neighbours).into_vec();
        pick.sort_unstable();
        for (dst, src) in pick.into_iter().enumerate() {
            s.idx[dst] = s.idx[src];
        }
        s.idx.truncate(p.max_neighbours);
    }
    splat(positions, f, p, s, out, k);
}

fn splat(
    positions: &[Vec3],
    f: &Frame,
    p: &HeightmapParams,
    s: &mut Scratch,
    out: &mut [f32],
    k: usize,
) {
    out[..k * k].fill(0.0);
    s.w.clear();
    s.w.resize(k * k, 0.0);
    let sigma = SIGMA_PER_PIXEL * 0.5; // σ = 5r/k in pixels of size 2r/k
    let reach = SUPPORT * sigma;
    let inv2s2 = -0.5 / (sigma * sigma);
    let b = f.bitangent();
    let inv_r = 1.0 / p.radius;
    let half = k as f32 * 0.5;
    s.wu.resize(k, 0.0);
    s.wv.resize(k, 0.0);
    for &i in &s.idx {
        let q = (positions[i as usize] - f.origin) * inv_r;
        let (u, v, h) = (q.dot(f.tangent), q.dot(b), q.dot(f.normal));
        // Pixel a has centre u = -1 + (2a+1)/k, so a = (u+1)k/2 - 1/2.
        let (pu, pv) = ((u + 1.0) * half - 0.5, (v + 1.0) * half - 0.5);
        let (a0, a1) = (
            (pu - reach).ceil().max(0.0) as usize,
            ((pu + reach).floor() as isize).min(k as isize - 1),
        );
        let (b0, b1) = (
            (pv - reach).ceil().max(0.0) as usize,
            ((pv + reach).floor() as isize).min(k as isize - 1),
        );
        if a1 < a0 as isize || b1 < b0 as isize {
            continue;
        }
        let (a1, b1) = (a1 as usize, b1 as usize);
        for a in a0..=a1 {
            s.wu[a] = exp_neg(inv2s2 * (a as f32 - pu).powi(2));
        }
        for r in b0..=b1 {
            s.wv[r] = exp_neg(inv2s2 * (r as f32 - pv).powi(2));
        }
        for r in b0..=b1 {
            let wv = s.wv[r];
            let row = r * k;
            for a in a0..=a1 {
                let w = wv * s.wu[a];
                s.w[row + a] += w;
                out[row + a] += w * h;
            }
        }
    }
    for (o, w) in out[..k * k].iter_mut().zip(&s.w) {
        *o = if *w > 1e-12 { *o / *w + 1.0 } else { 0.0 };
    }
}

/// Writes the dense heightmap of `mesh` around frame `f` into `out`: each pixel centre casts
/// rays both ways along the normal (up to `radius`·`reach`); hits give height/r + 1, misses
/// `empty`. `hits`, when given, receives each pixel's hit for interpolating vertex fields.
pub fn dense_into(
    mesh: &MeshIndex,
    f: &Frame,
    p: &HeightmapParams,
    reach: f32,
    empty: f32,
    out: &mut [f32],
    mut hits: Option<&mut [Option<Hit>]>,
) {
    let k = p.size;
    let b = f.bitangent();
    for r in 0..k {
        let v = -1.0 + (2 * r + 1) as f32 / k as f32;
        for a in 0..k {
            let u = -1.0 + (2 * a + 1) as f32 / k as f32;
            let o = f.origin + (f.tangent * u + b * v) * p.radius;
            let hit = mesh.raycast_two_sided(o, f.normal, p.radius * reach);
            out[r * k + a] = hit.map_or(empty, |h| h.t / p.radius + 1.0);
            if let Some(hs) = hits.as_deref_mut() {
                hs[r * k + a] = hit;
            }
        }
    }
}

/// Interpolates a per-vertex field of the mesh at a ray hit.
pub fn interpolate(mesh: &MeshIndex, field: &[f32], hit: &Hit) -> f32 {
    let f = mesh.mesh().faces[hit.face as usize];
    (0..3).map(|c| hit.bary[c] * field[f[c] as usize]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;

    fn plane(n: usize, h: f32, z: f32) -> Vec<Vec3> {
        (0..n * n)
            .map(|i| Vec3::new((i % n) as f32 * h, (i / n) as f32 * h, z))
            .collect()
    }

    #[test]
    fn a_plane_heightmap_is_one_wherever_occupied() {
        let pts = plane(50, 0.1, 2.0);
        let tree = KdTree::new(&pts);
        let f = Frame::new(Vec3::new(2.5, 2.5, 2.0), Vec3::Z, 0.3);
        let p = HeightmapParams::new(0.8, MAX_NEIGHBOURS_SHARPNESS);
        let mut out = vec![0.0; 64 * 64];
        sparse_into(
            &pts,
            None,
            &tree,
            0,
            &f,
            &p,
            &mut Scratch::default(),
            &mut out,
        );
        let occupied = out.iter().filter(|v| **v != 0.0).count();
        assert!(occupied > 64 * 64 / 2, "{occupied}");
        assert!(out.iter().all(|v| *v == 0.0 || (*v - 1.0).abs() < 1e-5));
        // The disc of radius r leaves the image corners empty.
        assert_eq!(out[0], 0.0);
        assert!((out[32 * 64 + 32] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn heights_are_scaled_by_the_radius_and_back_faces_culled() {
        let mut pts = plane(50, 0.1, 0.0);
        let tilt: Vec<Vec3> = pts
            .iter()
            .map(|p| Vec3::new(p.x, p.y, 0.5 * (p.x - 2.5)))
            .collect();
        pts.clone_from(&tilt);
        let tree = KdTree::new(&pts);
        let f = Frame::new(Vec3::new(2.5, 2.5, 0.0), Vec3::Z, 0.0);
        let p = HeightmapParams::new(1.0, MAX_NEIGHBOURS_SHARPNESS);
        let mut out = vec![0.0; 64 * 64];
        sparse_into(
            &pts,
            None,
            &tree,
            0,
            &f,
            &p,
            &mut Scratch::default(),
            &mut out,
        );
        // Along the tangent axis the height is linear in u; it has slope 0.5·(t·x) per unit u.
        let (c, e) = (out[32 * 64 + 32], out[32 * 64 + 48]);
        assert!((c - 1.0).abs() < 0.05);
        assert!(e != 1.0);
        let flipped = vec![-Vec3::Z; pts.len()];
        sparse_into(
            &pts,
            Some(&flipped),
            &tree,
            0,
            &f,
            &p,
            &mut Scratch::default(),
            &mut out,
        );
        assert!(out.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn neighbour_subset_is_seeded_per_point() {
        let pts = plane(60, 0.05, 0.0);
        let tree = KdTree::new(&pts);
        let f = Frame::new(Vec3::new(1.5, 1.5, 0.0), Vec3::Z, 0.0);
        let mut p = HeightmapParams::new(0.5, 100);
        let mut a = vec![0.0; 64 * 64];
        let mut b = vec![0.0; 64 * 64];
        let mut s = Scratch::default();
        sparse_into(&pts, None, &tree, 7, &f, &p, &mut s, &mut a);
        sparse_into(&pts, None, &tree, 7, &f, &p, &mut s, &mut b);
        assert_eq!(a, b);
        p.seed = 1;
        sparse_into(&pts, None, &tree, 7, &f, &p, &mut s, &mut b);
        assert_ne!(
            a.iter().map(|v| (*v != 0.0) as u32).collect::<Vec<_>>(),
            b.iter().map(|v| (*v != 0.0) as u32).collect::<Vec<_>>()
        );
    }

    #[test]
    fn dense_heightmap_of_a_sphere_matches_the_cap_height() {
        let idx = MeshIndex::new(shapes::icosphere(1.0, 5)).unwrap();
        let f = Frame::new(Vec3::Z, Vec3::Z, 0.0);
        let p = HeightmapParams {
            size: 16,
            ..HeightmapParams::new(0.5, 100)
        };
        let mut out = vec![0.0; 256];
        let mut hits = vec![None; 256];
        dense_into(&idx, &f, &p, 2.0, -1.0, &mut out, Some(&mut hits));
        for r in 0..16 {
            for a in 0..16 {
                let (u, v) = (
                    -1.0 + (2 * a + 1) as f32 / 16.0,
                    -1.0 + (2 * r + 1) as f32 / 16.0,
                );
                let d2 = (u * u + v * v) * 0.25;
                let want = ((1.0 - d2).sqrt() - 1.0) / 0.5 + 1.0;
                assert!(
                    (out[r * 16 + a] - want).abs() < 0.01,
                    "{} vs {want}",
                    out[r * 16 + a]
                );
                let field: Vec<f32> = idx.mesh().vertices.iter().map(|v| v.z).collect();
                let z = interpolate(&idx, &field, hits[r * 16 + a].as_ref().unwrap());
                assert!((z - (1.0 - d2).sqrt()).abs() < 0.01);
            }
        }
    }
}
