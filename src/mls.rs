//! Moving least-squares projection onto the proxy surface (thesis Algorithm 1).
//!
//! The neighbour list is fetched once with a margin and reused across the five iterations
//! and across nearby projections (consecutive points of a radial-grid spoke).

use glam::Vec3;

use crate::spatial::KdTree;

/// Default MLS kernel radius, in δ.
pub const DEFAULT_RADIUS: f32 = 3.0;
/// Optimisation iterations of Algorithm 1.
pub const ITERATIONS: usize = 5;

/// The proxy surface S̄_r of an oriented cloud: positions, normals and kernel radius `r`
/// (input units; r = 3δ by default).
pub struct Surface<'a> {
    positions: &'a [Vec3],
    normals: &'a [Vec3],
    tree: &'a KdTree,
    r: f32,
    attr: Option<&'a [f32]>,
}

/// A projected point on the proxy surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Position on the surface.
    pub point: Vec3,
    /// Unit surface normal there.
    pub normal: Vec3,
    /// Kernel-weighted average of the surface attribute (0 without one).
    pub value: f32,
    /// False when no input point lay within `r`; `point` is then the query.
    pub ok: bool,
}

/// Reusable neighbour cache; one per thread.
pub struct Scratch {
    center: Vec3,
    valid: bool,
    margin: f32,
    idx: Vec<u32>,
    pts: Vec<Vec3>,
    nrm: Vec<Vec3>,
    val: Vec<f32>,
}

impl Scratch {
    /// A cache whose neighbour list stays valid while projections stay within `margin`·r of
    /// where it was fetched.
    pub fn new(margin: f32) -> Self {
        Self {
            center: Vec3::ZERO,
            valid: false,
            margin: margin.max(0.0),
            idx: Vec::with_capacity(128),
            pts: Vec::with_capacity(128),
            nrm: Vec::with_capacity(128),
            val: Vec::with_capacity(128),
        }
    }

    /// Forgets the cached neighbours.
    pub fn invalidate(&mut self) {
        self.valid = false;
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new(0.25)
    }
}

impl<'a> Surface<'a> {
    /// The proxy surface of `positions`/`normals` with kernel radius `r` (input units).
    pub fn new(positions: &'a [Vec3], normals: &'a [Vec3], tree: &'a KdTree, r: f32) -> Self {
        Self {
            positions,
            normals,
            tree,
            r,
            attr: None,
        }
    }

    /// Also interpolates `attr` (one value per point) at every projection.
    pub fn with_attribute(mut self, attr: &'a [f32]) -> Self {
        self.attr = Some(attr);
        self
    }

    /// Kernel radius in input units.
    pub fn radius(&self) -> f32 {
        self.r
    }

    fn fetch(&self, p: Vec3, s: &mut Scratch) {
        let reach = self.r * (1.0 + s.margin);
        self.tree.within_into(p, reach, &mut s.idx);
        // Sorted indices make the summation order, and so the result, independent of
        // the tree's traversal order.
        s.idx.sort_unstable();
        s.pts.clear();
        s.nrm.clear();
        s.val.clear();
        for &i in &s.idx {
            s.pts.push(self.positions[i as usize]);
            s.nrm.push(self.normals[i as usize]);
            if let Some(a) = self.attr {
                s.val.push(a[i as usize]);
            }
        }
        s.center = p;
        s.valid = true;
    }

    /// Projects `p` (with approximate normal `n`) onto the surface: M̄_r(p, n).
    pub fn project(&self, p: Vec3, n: Vec3, s: &mut Scratch) -> Projection {
        let r2 = self.r * self.r;
        let k = -4.5 / r2; // exp(-d²/(2(r/3)²))
        let mut pb = p;
        let mut nb = n;
        let mut value = 0.0;
        for _ in 0..ITERATIONS {
            if !s.valid || pb.distance_squared(s.center) > (s.margin * self.r).powi(2) {
                self.fetch(pb, s);
            }
            let (mut xs, mut ns, mut ws, mut vs) = (Vec3::ZERO, Vec3::ZERO, 0f32, 0f32);
            for (j, (x, nx)) in s.pts.iter().zip(&s.nrm).enumerate() {
                let d2 = x.distance_squared(pb);
                if d2 <= r2 {
                    let w = (k * d2).exp();
                    ws += w;
                    xs += *x * w;
                    ns += *nx * w;
                    if let Some(v) = s.val.get(j) {
                        vs += w * v;
                    }
                }
            }
            if ws <= 0.0 {
                return Projection {
                    point: pb,
                    normal: nb,
                    value: 0.0,
                    ok: false,
                };
            }
            let navg = ns.normalize_or_zero();
            let navg = if navg == Vec3::ZERO { nb } else { navg };
            let xavg = xs / ws;
            pb += navg * (xavg - pb).dot(navg);
            nb = navg;
            value = vs / ws;
        }
        Projection {
            point: pb,
            normal: nb,
            value,
            ok: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::{add_normal_noise, sample_uniform};
    use crate::shapes;

    fn grid_plane(n: usize, h: f32) -> (Vec<Vec3>, Vec<Vec3>) {
        let p = (0..n * n)
            .map(|i| Vec3::new((i % n) as f32 * h, (i / n) as f32 * h, 0.25))
            .collect();
        (p, vec![Vec3::Z; n * n])
    }

    #[test]
    fn a_plane_stays_a_plane() {
        let (p, n) = grid_plane(40, 0.1);
        let t = KdTree::new(&p);
        let s = Surface::new(&p, &n, &t, 0.3);
        let mut sc = Scratch::default();
        for q in [
            Vec3::new(1.0, 1.3, 0.4),
            Vec3::new(2.05, 1.77, 0.1),
            Vec3::new(0.5, 3.0, 0.26),
        ] {
            let pr = s.project(q, Vec3::new(0.1, 0.0, 1.0).normalize(), &mut sc);
            assert!(pr.ok);
            assert!((pr.point.z - 0.25).abs() < 1e-5, "{pr:?}");
            assert!((pr.point.truncate() - q.truncate()).length() < 1e-5);
            assert!(pr.normal.dot(Vec3::Z) > 0.99999);
        }
        assert!(!s.project(Vec3::new(10.0, 10.0, 0.0), Vec3::Z, &mut sc).ok);
    }

    #[test]
    fn projection_reduces_radial_error_on_a_noisy_sphere() {
        let mesh = shapes::icosphere(1.0, 5);
        let mut c = sample_uniform(&mesh, 20_000, 11);
        let tree = KdTree::new(&c.positions);
        let delta = crate::spatial::delta(&c.positions, &tree);
        add_normal_noise(&mut c, 1.5 * delta, 12);
        let n = c.normals.clone().unwrap();
        let tree = KdTree::new(&c.positions);
        let s = Surface::new(&c.positions, &n, &tree, 3.0 * delta * 1.64);
        let mut sc = Scratch::default();
        let rms = |v: &mut dyn Iterator<Item = Vec3>| {
            let (s, k) = v.fold((0f64, 0usize), |(s, k), p| {
                (s + ((p.length() - 1.0) as f64).powi(2), k + 1)
            });
            (s / k as f64).sqrt()
        };
        let before = rms(&mut c.positions.iter().copied());
        let after = rms(&mut c
            .positions
            .iter()
            .zip(&n)
            .map(|(p, nn)| s.project(*p, *nn, &mut sc).point));
        assert!(after < 0.6 * before, "before {before}, after {after}");
    }
}
