//! Moving least-squares projection onto the proxy surface (thesis Algorithm 1).
//!
//! The neighbour list is fetched once with a margin and reused across the five iterations
//! and across nearby projections (consecutive points of a radial-grid spoke). Iterations stop
//! early once a step moves the point less than 1e-6 r.

use glam::Vec3;

use crate::core::kernel::exp_neg;
use crate::core::spatial::KdTree;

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

/// Reusable neighbour lists; one per thread.
///
/// An outer list (fetched from the tree with a wide margin) serves many nearby projections;
/// an inner list filtered from it (margin 0.1 r) serves the iterations of one projection.
/// Lists keep the tree's order, so call [`Scratch::invalidate`] at the start of each
/// independent unit of work (a point, a grid) to make results independent of scheduling.
pub struct Scratch {
    outer_margin: f32,
    outer_center: Vec3,
    outer_valid: bool,
    outer: Vec<u32>,
    center: Vec3,
    valid: bool,
    /// Inner list as structure of arrays, padded to a multiple of [`LANES`].
    soa: [Vec<f32>; 7],
}

/// Accumulator lanes of the weight loop (lets the compiler vectorise it).
const LANES: usize = 8;
/// Coordinate of padding entries: far enough to get zero weight, small enough that
/// 0 × PAD stays 0.
const PAD: f32 = 1e18;

/// Margin of the inner list, in r.
const INNER_MARGIN: f32 = 0.1;
/// Iterations stop early once a step moves the point less than this, in r.
const CONVERGED: f32 = 1e-6;

impl Scratch {
    /// Lists whose outer fetch stays valid while projections stay within `margin`·r of it.
    pub fn new(margin: f32) -> Self {
        Self {
            outer_margin: margin.max(INNER_MARGIN),
            outer_center: Vec3::ZERO,
            outer_valid: false,
            outer: Vec::with_capacity(256),
            center: Vec3::ZERO,
            valid: false,
            soa: std::array::from_fn(|_| Vec::with_capacity(64)),
        }
    }

    /// Forgets the cached neighbours.
    pub fn invalidate(&mut self) {
        self.valid = false;
        self.outer_valid = false;
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new(INNER_MARGIN)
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

    fn push(&self, s: &mut Scratch, i: u32) {
        let (p, n) = (self.positions[i as usize], self.normals[i as usize]);
        let v = self.attr.map_or(0.0, |a| a[i as usize]);
        for (col, x) in s.soa.iter_mut().zip([p.x, p.y, p.z, n.x, n.y, n.z, v]) {
            col.push(x);
        }
    }

    fn fetch(&self, p: Vec3, s: &mut Scratch) {
        for col in &mut s.soa {
            col.clear();
        }
        let inner = self.r * (1.0 + INNER_MARGIN);
        if s.outer_margin <= INNER_MARGIN {
            self.tree.within_into(p, inner, &mut s.outer);
        } else {
            let slack = (s.outer_margin - INNER_MARGIN) * self.r;
            if !s.outer_valid || p.distance_squared(s.outer_center) > slack * slack {
                self.tree
                    .within_into(p, self.r * (1.0 + s.outer_margin), &mut s.outer);
                s.outer_center = p;
                s.outer_valid = true;
            }
        }
        let inner2 = inner * inner;
        let outer = std::mem::take(&mut s.outer);
        for &i in &outer {
            if self.positions[i as usize].distance_squared(p) <= inner2 {
                self.push(s, i);
            }
        }
        s.outer = outer;
        while !s.soa[0].len().is_multiple_of(LANES) {
            for (k, col) in s.soa.iter_mut().enumerate() {
                col.push(if k < 3 { PAD } else { 0.0 });
            }
        }
        s.center = p;
        s.valid = true;
    }

    /// Kernel sums at `pb` over the inner list: Σw, Σw·x, Σw·n, Σw·value.
    #[inline]
    fn sums(&self, s: &Scratch, pb: Vec3) -> (f32, Vec3, Vec3, f32) {
        let r2 = self.r * self.r;
        let k = -4.5 / r2; // exp(-d²/(2(r/3)²))
        let mut acc = [[0f32; LANES]; 8];
        let [px, py, pz, nx, ny, nz, val] = &s.soa;
        let lanes = |v: &[f32], c: usize| -> [f32; LANES] {
            let mut a = [0f32; LANES];
            a.copy_from_slice(&v[c..c + LANES]);
            a
        };
        for c in (0..px.len()).step_by(LANES) {
            let (x, y, z) = (lanes(px, c), lanes(py, c), lanes(pz, c));
            let (a, b, e, v) = (lanes(nx, c), lanes(ny, c), lanes(nz, c), lanes(val, c));
            let mut w = [0f32; LANES];
            for l in 0..LANES {
                let (dx, dy, dz) = (x[l] - pb.x, y[l] - pb.y, z[l] - pb.z);
                let d2 = dx * dx + dy * dy + dz * dz;
                let g = exp_neg(k * d2);
                w[l] = if d2 <= r2 { g } else { 0.0 };
            }
            for l in 0..LANES {
                acc[0][l] += w[l];
                acc[1][l] += w[l] * x[l];
                acc[2][l] += w[l] * y[l];
                acc[3][l] += w[l] * z[l];
                acc[4][l] += w[l] * a[l];
                acc[5][l] += w[l] * b[l];
                acc[6][l] += w[l] * e[l];
                acc[7][l] += w[l] * v[l];
            }
        }
        let t: [f32; 8] = std::array::from_fn(|i| acc[i].iter().sum());
        (
            t[0],
            Vec3::new(t[1], t[2], t[3]),
            Vec3::new(t[4], t[5], t[6]),
            t[7],
        )
    }

    /// Projects `p` (with approximate normal `n`) onto the surface: M̄_r(p, n).
    pub fn project(&self, p: Vec3, n: Vec3, s: &mut Scratch) -> Projection {
        let reuse2 = (INNER_MARGIN * self.r).powi(2);
        let still2 = (CONVERGED * self.r).powi(2);
        let mut pb = p;
        let mut nb = n;
        let mut value = 0.0;
        for _ in 0..ITERATIONS {
            if !s.valid || pb.distance_squared(s.center) > reuse2 {
                self.fetch(pb, s);
            }
            let (ws, xs, ns, vs) = self.sums(s, pb);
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
            let step = navg * (xs / ws - pb).dot(navg);
            pb += step;
            nb = navg;
            value = vs / ws;
            if step.length_squared() < still2 {
                break;
            }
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
    use crate::core::sampling::{add_normal_noise, sample_uniform};
    use crate::core::shapes;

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
        let delta = crate::core::spatial::delta(&c.positions, &tree);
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
