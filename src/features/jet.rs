//! Weighted least-squares surfaces of a neighbourhood: the PCA plane of its samples and a
//! quadric height field ("jet") over that plane, shrunk toward the plane by its variance. The
//! samples are gathered once into coordinate arrays and summed four at a time.

use glam::{Mat3, Vec2, Vec3, Vec4};

use crate::core::linalg::solve;
use crate::core::normals::sym_eigen;

/// Scales the variance in the jet's shrink factor. Shrinking toward the plane trades the
/// jet's variance for a bias that later passes do not average away: on the val split, 4 gave
/// all-point D2M ratios 0.555 / 0.626 (1.5δ / 3δ) against 0.646 / 0.692 unshrunk, but shrank
/// a low-noise sphere by half its noise; 0.5 (0.605 / 0.670) is the largest tried that keeps
/// that shrinkage under a quarter of the noise (docs/results.md).
const JET_VARIANCE_INFLATION: f64 = 0.5;

/// A sheet's plane fitted from positions must face within 45° of its mode's normals.
const AGREE_COS: f32 = 0.707;

/// Samples per SIMD register: glam's `Vec4` is one.
const LANES: usize = 4;

/// Samples per block of f32 sums; the blocks are added in f64, so a sum's rounding is that of
/// one block's.
const BLOCK: usize = 256;

/// The degree of each of the jet's terms 1, u, v, u², uv, v².
const JET_DEGREE: [i32; 6] = [0, 1, 1, 2, 2, 2];

/// The powers (a, b) of u and v in each of the jet's terms.
const JET_POWERS: [(usize, usize); 6] = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)];

/// Samples with a weight at most this are left out.
const MIN_WEIGHT: f32 = 1e-6;

/// A quadric height field over a plane: h = c0 + c1 u + c2 v + c3 u² + c4 uv + c5 v².
#[derive(Debug, Clone, Copy)]
pub struct Jet {
    origin: Vec3,
    t1: Vec3,
    t2: Vec3,
    n: Vec3,
    c: [f32; 6],
}

impl Jet {
    /// The plane through `origin` with unit normal `n`, as a jet.
    pub fn plane(origin: Vec3, n: Vec3) -> Self {
        let (t1, t2) = n.any_orthonormal_pair();
        Jet {
            origin,
            t1,
            t2,
            n,
            c: [0.0; 6],
        }
    }

    /// The surface point over (u, v) and its unit normal.
    pub(crate) fn at(&self, uv: Vec2) -> (Vec3, Vec3) {
        let (u, v, c) = (uv.x, uv.y, &self.c);
        let h = c[0] + c[1] * u + c[2] * v + c[3] * u * u + c[4] * u * v + c[5] * v * v;
        let (hu, hv) = (
            c[1] + 2.0 * c[3] * u + c[4] * v,
            c[2] + c[4] * u + 2.0 * c[5] * v,
        );
        let x = self.origin + self.t1 * u + self.t2 * v + self.n * h;
        (
            x,
            (self.n - hu * self.t1 - hv * self.t2).normalize_or(self.n),
        )
    }

    /// Signed height of `q` above the surface, along the base plane's normal.
    pub(crate) fn residual(&self, q: Vec3) -> f32 {
        let d = q - self.origin;
        let (x, _) = self.at(Vec2::new(d.dot(self.t1), d.dot(self.t2)));
        self.n.dot(q - x)
    }

    /// The surface point under `q` (along the base plane's normal) and its normal.
    pub(crate) fn under(&self, q: Vec3) -> (Vec3, Vec3) {
        let d = q - self.origin;
        self.at(Vec2::new(d.dot(self.t1), d.dot(self.t2)))
    }
}

/// Weighted samples as offsets from a centre (input units), in coordinate arrays padded with
/// weight-0 samples to whole lanes; `u`, `v`, `h` hold their coordinates over a jet's plane.
#[derive(Default)]
struct Samples {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    w: Vec<f32>,
    u: Vec<f32>,
    v: Vec<f32>,
    h: Vec<f32>,
}

thread_local!(static SAMPLES: std::cell::RefCell<Samples> = std::cell::RefCell::new(Samples::default()));

impl Samples {
    /// The items' positions as offsets from `centre`, and their weights.
    fn gather(&mut self, centre: Vec3, items: impl Iterator<Item = (Vec3, Vec3, f32)>) {
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.w] {
            v.clear();
        }
        for (q, _, w) in items {
            if w <= MIN_WEIGHT {
                continue;
            }
            let d = q - centre;
            self.x.push(d.x);
            self.y.push(d.y);
            self.z.push(d.z);
            self.w.push(w);
        }
        while !self.w.len().is_multiple_of(LANES) {
            for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.w] {
                v.push(0.0);
            }
        }
    }

    /// The PCA plane through the samples' weighted centroid: (a point on it, its unit normal
    /// turned toward `m`), the point as an offset from the centre; `None` without weight.
    fn plane(&self, m: Vec3) -> Option<(Vec3, Vec3)> {
        let [sw, sx, sy, sz] = sums([&self.x, &self.y, &self.z, &self.w], |x, y, z, w| {
            [w, w * x, w * y, w * z]
        });
        if sw <= 0.0 {
            return None;
        }
        let a = (Vec3::new(sx as f32, sy as f32, sz as f32)) / sw as f32;
        let (ax, ay, az) = (Vec4::splat(a.x), Vec4::splat(a.y), Vec4::splat(a.z));
        let c = sums([&self.x, &self.y, &self.z, &self.w], |x, y, z, w| {
            let (dx, dy, dz) = (x - ax, y - ay, z - az);
            let (wx, wy, wz) = (w * dx, w * dy, w * dz);
            [wx * dx, wx * dy, wx * dz, wy * dy, wy * dz, wz * dz]
        })
        .map(|c| c as f32);
        let cov = Mat3::from_cols(
            Vec3::new(c[0], c[1], c[2]),
            Vec3::new(c[1], c[3], c[4]),
            Vec3::new(c[2], c[4], c[5]),
        );
        let (_, vecs) = sym_eigen(cov);
        let mut n = vecs[0];
        if n.dot(m) < 0.0 {
            n = -n;
        }
        // A plane the mode's own normals disagree with is a strip's: the points of one mode
        // line up along an edge, and any plane through that line fits them. Keep the line, and
        // turn the plane about it toward the mode.
        if n.dot(m) < AGREE_COS {
            n = (m - vecs[2] * m.dot(vecs[2])).normalize_or(m);
        }
        Some((a, n))
    }

    /// The jet over the plane through `foot` (an offset from the centre) with unit normal `n`;
    /// see [`fit_jet`].
    fn jet(&mut self, foot: Vec3, n: Vec3, curvature_f: f64) -> Option<([f32; 6], Vec3, Vec3)> {
        let (t1, t2) = n.any_orthonormal_pair();
        let frame = |x: &[f32], y: &[f32], z: &[f32], e: Vec3, out: &mut Vec<f32>| {
            out.clear();
            out.extend(x.iter().zip(y).zip(z).map(|((&x, &y), &z)| {
                (x - foot.x) * e.x + (y - foot.y) * e.y + (z - foot.z) * e.z
            }));
        };
        frame(&self.x, &self.y, &self.z, t1, &mut self.u);
        frame(&self.x, &self.y, &self.z, t2, &mut self.v);
        frame(&self.x, &self.y, &self.z, n, &mut self.h);
        self.heights(curvature_f).map(|c| (c, t1, t2))
    }

    /// The jet's coefficients over `u`, `v`, `h` (input units).
    #[allow(clippy::needless_range_loop)]
    fn heights(&mut self, curvature_f: f64) -> Option<[f32; 6]> {
        if self.w.is_empty() {
            return None;
        }
        // Lengths in units of the samples' RMS spread over the plane, so that the ridge and the
        // solver's pivot test mean the same for a part in millimetres as in metres: with raw
        // lengths the ridge outweighed the curvature moments (∝ length⁴) of a part 0.2 units
        // across (regression test below). Scaled first, the f32 sums stay near 1.
        let [sw, suv] = sums([&self.u, &self.v, &self.h, &self.w], |u, v, _, w| {
            [w, w * (u * u + v * v)]
        });
        let spread = (suv / sw.max(f64::MIN_POSITIVE)).sqrt();
        if !(spread.is_finite() && spread > 0.0) {
            return None;
        }
        let inv = (1.0 / spread) as f32;
        for x in [&mut self.u, &mut self.v, &mut self.h] {
            x.iter_mut().for_each(|x| *x *= inv);
        }
        // Every product of two terms is a moment u^a v^b of degree ≤ 4 (15 of them), and the
        // right-hand side is Σ w h·term (6); one pass gathers them with Σ w h² and Σ w².
        let m = sums([&self.u, &self.v, &self.h, &self.w], |u, v, h, w| {
            let (uu, uv, vv) = (u * u, u * v, v * v);
            let (wu, wv, wh) = (w * u, w * v, w * h);
            [
                w,
                wu,
                wv,
                wu * u,
                wu * v,
                wv * v,
                wu * uu,
                wu * uv,
                wu * vv,
                wv * vv,
                wu * u * uu,
                wu * u * uv,
                wu * u * vv,
                wu * v * vv,
                wv * v * vv,
                wh,
                wh * u,
                wh * v,
                wh * uu,
                wh * uv,
                wh * vv,
                wh * h,
                w * w,
            ]
        });
        // The index in `m` of the moment u^a v^b.
        let at = |a: usize, b: usize| -> usize {
            let d = a + b;
            d * (d + 1) / 2 + b
        };
        let mut ata = [[0f64; 6]; 6];
        let mut atb = [0f64; 6];
        for i in 0..6 {
            let (ai, bi) = JET_POWERS[i];
            atb[i] = m[15 + i];
            for j in 0..6 {
                let (aj, bj) = JET_POWERS[j];
                ata[i][j] = m[at(ai + aj, bi + bj)];
            }
        }
        let (swhh, w2) = (m[21], m[22]);
        for i in 0..6 {
            // A little ridge keeps a strip of points (one face of a thin wall) solvable.
            ata[i][i] += 1e-6 * sw;
        }
        let plane_m: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| ata[i][j]));
        let cq = solve(ata, atb)?;
        let cp = solve(plane_m, [atb[0], atb[1], atb[2]])?;
        let mut unit = [0f64; 6];
        unit[0] = 1.0;
        let alpha = solve(ata, unit)?;
        let beta = solve(plane_m, [1.0, 0.0, 0.0])?;
        // The foot's step c0(jet) − c0(plane) is Σ wᵢ (rᵢ·g) hᵢ with g = α − (β, 0, 0, 0); its
        // variance is σ² Σ wᵢ² (rᵢ·g)², σ² the jet's residual variance.
        let g: [f32; 6] =
            std::array::from_fn(|k| (alpha[k] - if k < 3 { beta[k] } else { 0.0 }) as f32);
        let [g2] = sums([&self.u, &self.v, &self.h, &self.w], |u, v, _, w| {
            let rg = g[0] + g[1] * u + g[2] * v + g[3] * u * u + g[4] * u * v + g[5] * v * v;
            let wrg = w * rg;
            [wrg * wrg]
        });
        // The jet's weighted residual sum, from the normal equations.
        let rss = (swhh - (0..6).map(|i| cq[i] * atb[i]).sum::<f64>()).max(0.0);
        let n_eff = sw * sw / w2.max(f64::MIN_POSITIVE);
        let var = rss / sw * n_eff / (n_eff - 6.0).max(1.0) * g2;
        let step = cq[0] - cp[0];
        let keep = if step * step > 0.0 {
            (1.0 - JET_VARIANCE_INFLATION * var / (step * step)).max(0.0)
        } else {
            0.0
        };
        // The curvature terms' reduction of the residuals, per term, against the jet's residual
        // variance; a sample of weight w counts as w̄₂ = Σw²/Σw samples.
        let keep = if curvature_f > 0.0 {
            let rss_plane = (swhh - (0..3).map(|i| cp[i] * atb[i]).sum::<f64>()).max(0.0);
            let wbar2 = w2 / sw.max(f64::MIN_POSITIVE);
            let dof = (sw - 6.0 * wbar2).max(wbar2);
            let f = (rss_plane - rss).max(0.0) / (3.0 * wbar2) / (rss / dof).max(f64::MIN_POSITIVE);
            if f < curvature_f {
                0.0
            } else {
                keep
            }
        } else {
            keep
        };
        // Back to input units: the term of degree d scales as spread^(1 − d).
        Some(std::array::from_fn(|k| {
            let plane = if k < 3 { cp[k] } else { 0.0 };
            ((plane + keep * (cq[k] - plane)) * spread.powi(1 - JET_DEGREE[k])) as f32
        }))
    }
}

/// Σ over the samples of each of `K` terms of their four coordinate arrays, four samples at a
/// time in f32 within a block, the blocks added up in f64.
#[inline(always)]
fn sums<const K: usize>(
    a: [&[f32]; 4],
    term: impl Fn(Vec4, Vec4, Vec4, Vec4) -> [Vec4; K],
) -> [f64; K] {
    let mut total = [0f64; K];
    let n = a[3].len();
    for b in (0..n).step_by(BLOCK) {
        let mut acc = [Vec4::ZERO; K];
        for c in (b..(b + BLOCK).min(n)).step_by(LANES) {
            let t = term(
                Vec4::from_slice(&a[0][c..]),
                Vec4::from_slice(&a[1][c..]),
                Vec4::from_slice(&a[2][c..]),
                Vec4::from_slice(&a[3][c..]),
            );
            for k in 0..K {
                acc[k] += t[k];
            }
        }
        for k in 0..K {
            total[k] += acc[k].as_dvec4().element_sum();
        }
    }
    total
}

/// Projects `p` onto the weighted least-squares plane of the points (its normal the smallest
/// principal axis, turned toward `m`): the positions alone decide the plane, so neighbours
/// whose normals are blurred by the edge do not tilt it. Returns the foot and the normal.
pub(crate) fn pca_plane(
    p: Vec3,
    m: Vec3,
    items: impl Iterator<Item = (Vec3, Vec3, f32)>,
) -> (Vec3, Vec3) {
    SAMPLES.with(|s| {
        let s = &mut *s.borrow_mut();
        s.gather(p, items);
        match s.plane(m) {
            Some((a, n)) => (p + n * n.dot(a), n),
            None => (p, m),
        }
    })
}

/// The jet of the weighted points over the plane through `foot` with normal `n`, its step off
/// the plane shrunk by its variance (`JET_VARIANCE_INFLATION`); the plane itself when the
/// curvature terms' F statistic is under `curvature_f` (0: no such test). `None` when
/// singular.
pub(crate) fn fit_jet(
    foot: Vec3,
    n: Vec3,
    items: impl Iterator<Item = (Vec3, Vec3, f32)>,
    curvature_f: f64,
) -> Option<Jet> {
    SAMPLES.with(|s| {
        let s = &mut *s.borrow_mut();
        s.gather(foot, items);
        let (c, t1, t2) = s.jet(Vec3::ZERO, n, curvature_f)?;
        Some(Jet {
            origin: foot,
            t1,
            t2,
            n,
            c,
        })
    })
}

/// [`pca_plane`] of `p`, and [`fit_jet`] over that plane, from one gather of the items:
/// ((the foot, the plane's normal), the jet).
pub(crate) fn plane_and_jet(
    p: Vec3,
    m: Vec3,
    items: impl Iterator<Item = (Vec3, Vec3, f32)>,
    curvature_f: f64,
) -> ((Vec3, Vec3), Option<Jet>) {
    SAMPLES.with(|s| {
        let s = &mut *s.borrow_mut();
        s.gather(p, items);
        let Some((a, n)) = s.plane(m) else {
            return ((p, m), None);
        };
        let foot = n * n.dot(a);
        let jet = s.jet(foot, n, curvature_f).map(|(c, t1, t2)| Jet {
            origin: p + foot,
            t1,
            t2,
            n,
            c,
        });
        ((p + foot, n), jet)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::kernel::exp_neg;

    #[test]
    fn regression_a_part_a_thousand_times_smaller_gets_the_same_jet() {
        // The solver's ridge was in absolute units: on the octagonal pocket (0.23 units
        // across) it outweighed the curvature moments and flattened every face.
        let cap = |x: f32, y: f32| 2.0 - (4.0 - x * x - y * y).sqrt();
        let height_at = |scale: f32| {
            let items = (-10..=10)
                .flat_map(|i| (-10..=10).map(move |j| (i as f32 * 0.05, j as f32 * 0.05)))
                .map(|(x, y)| {
                    let w = exp_neg(-(x * x + y * y) / 0.5);
                    (Vec3::new(x, y, cap(x, y)) * scale, Vec3::Z, w)
                });
            let jet = fit_jet(Vec3::ZERO, Vec3::Z, items, 0.0).expect("a jet");
            jet.under(Vec3::new(0.4, 0.3, 0.0) * scale).0.z / scale
        };
        let want = cap(0.4, 0.3);
        for scale in [1.0, 1e-3] {
            let got = height_at(scale);
            assert!(
                (got - want).abs() < 0.03 * want,
                "scale {scale}: height {got}, the cap's {want}"
            );
        }
    }

    /// Mean |height error| at the origin of jets fitted (with `curvature_f`) to 40 noisy
    /// samplings of `height` over the half-disc u ≤ 0 of radius 32: one face of an edge at
    /// u = 0, as the refit sees it.
    fn half_disc_error(height: impl Fn(f32, f32) -> f32, noise: f32, curvature_f: f64) -> f32 {
        use rand::Rng;
        use rand_distr::Distribution;
        let mut rng = crate::core::seed::run_rng(7);
        let gauss = rand_distr::Normal::new(0.0, noise).unwrap();
        let mut sum = 0.0;
        for _ in 0..40 {
            let mut items = Vec::new();
            while items.len() < 1500 {
                let (u, v) = (
                    -32.0 * rng.random::<f32>(),
                    64.0 * rng.random::<f32>() - 32.0,
                );
                if u * u + v * v > 32.0 * 32.0 {
                    continue;
                }
                let e = gauss.sample(&mut rng);
                let w = exp_neg(-(u * u + v * v) / (2.0 * 16.0 * 16.0));
                items.push((Vec3::new(u, v, height(u, v) + e), Vec3::Z, w));
            }
            let jet = fit_jet(Vec3::ZERO, Vec3::Z, items.into_iter(), curvature_f).unwrap();
            sum += (jet.under(Vec3::ZERO).0.z - height(0.0, 0.0)).abs();
        }
        sum / 40.0
    }

    #[test]
    fn the_curvature_test_flattens_a_noisy_half_plane_and_keeps_a_curved_one() {
        // A flat face, noise 1.5: at the edge the jet's free curvature is all variance, which
        // the shrink alone leaves in part (here 0.081 against 0.063 with the refit's threshold, 10).
        let flat = |_: f32, _: f32| 0.0;
        let (free, tested) = (
            half_disc_error(flat, 1.5, 0.0),
            half_disc_error(flat, 1.5, 10.0),
        );
        assert!(
            tested < 0.9 * free,
            "flat: untested {free}, tested {tested}"
        );
        // A cylinder of radius 30 across the edge: the test keeps the jet (0.10 off), where
        // the plane is 1.8 off.
        let bent = |u: f32, _: f32| u * u / 60.0;
        let (plane, tested) = (
            half_disc_error(bent, 1.5, 1e9),
            half_disc_error(bent, 1.5, 10.0),
        );
        assert!(tested < 0.5 * plane, "bent: plane {plane}, tested {tested}");
    }
}
