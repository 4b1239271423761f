//! Weighted surface fits to points with normals: the mean plane, or the algebraic sphere of
//! Guennebaud & Gross (2007), and the projection of a point onto them.

use glam::Vec3;

/// Projects `p` onto the surface fitted to `items` (point, normal, weight): the plane through
/// their weighted mean along their mean normal, or with `sphere` the algebraic sphere fitted to
/// their points and normals (falling back to the plane when the sphere is degenerate or its
/// projection lands farther than `radius`). Returns the projection and the surface normal
/// there, on the side of the mean normal (`(p, n)` when nothing has weight).
pub fn project(
    p: Vec3,
    n: Vec3,
    items: impl Iterator<Item = (Vec3, Vec3, f32)>,
    sphere: bool,
    radius: f32,
) -> (Vec3, Vec3) {
    // Moments about p keep the sphere fit well conditioned at any coordinate offset.
    let (mut sw, mut sq, mut sn, mut sqn, mut sqq) =
        (0.0f32, Vec3::ZERO, Vec3::ZERO, 0.0f32, 0.0f32);
    for (q, nj, w) in items {
        let q = q - p;
        sw += w;
        sq += w * q;
        sn += w * nj;
        sqn += w * q.dot(nj);
        sqq += w * q.length_squared();
    }
    if sw <= 0.0 {
        return (p, n);
    }
    let (a, c) = (sq / sw, sn / sw);
    let nb = sn.normalize_or(n);
    let plane = (p + nb * a.dot(nb), nb);
    if !sphere {
        return plane;
    }
    let (b, d) = (sqn / sw, sqq / sw);
    let spread = d - a.length_squared();
    if spread <= f32::EPSILON * d.max(f32::MIN_POSITIVE) {
        return plane;
    }
    // Scalar field s(x) = u0 + u·x + u4·|x|², its gradient fitted to the normals.
    let u4 = 0.5 * (b - a.dot(c)) / spread;
    let u = c - 2.0 * u4 * a;
    let u0 = -u.dot(a) - u4 * d;
    // Newton steps along the gradient from p (x = 0) onto the zero set.
    let mut x = Vec3::ZERO;
    for _ in 0..4 {
        let g = u + 2.0 * u4 * x;
        let g2 = g.length_squared();
        if g2 <= f32::MIN_POSITIVE {
            return plane;
        }
        x -= (u0 + u.dot(x) + u4 * x.length_squared()) / g2 * g;
    }
    let g = (u + 2.0 * u4 * x).normalize_or(nb);
    if !x.is_finite() || x.length() > radius {
        return plane;
    }
    (p + x, if g.dot(nb) < 0.0 { -g } else { g })
}
