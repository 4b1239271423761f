//! Point splatting with a depth buffer: each point a shaded disc, nearest wins.

use glam::{Vec2, Vec3};

use super::view::View;

/// The pixel rectangle points are fitted into: `(x, y, width, height)`.
pub type Area = (u32, u32, u32, u32);

/// Points to draw: positions, colours and optional normals (for shading), all one per point.
pub struct Splats<'a> {
    /// Positions (any frame; the picture is fitted to their extent).
    pub positions: &'a [Vec3],
    /// Colour of each point.
    pub colors: &'a [[u8; 3]],
    /// Normals for Lambert shading, if known.
    pub normals: Option<&'a [Vec3]>,
    /// Points drawn 1.6× larger (edge points), if any.
    pub emphasise: Option<&'a [bool]>,
    /// The point spacing δ, which sets the disc size (input units).
    pub delta: f32,
}

/// Draws `s` seen from `view` into an RGBA buffer of `width × height` (white background),
/// fitted into `area`; the same input gives the same bytes.
pub fn splat(s: &Splats, view: View, width: u32, height: u32, area: Area) -> Vec<u8> {
    let (w, h) = (width as usize, height as usize);
    let mut rgba = vec![255u8; w * h * 4];
    let mut depth = vec![f32::NEG_INFINITY; w * h];
    let n = s.positions.len();
    if n == 0 {
        return rgba;
    }
    let (right, up, back) = view.basis();
    let uv: Vec<Vec2> = s
        .positions
        .iter()
        .map(|p| Vec2::new(p.dot(right), p.dot(up)))
        .collect();
    let (lo, hi) = uv.iter().fold(
        (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
        |(lo, hi), q| (lo.min(*q), hi.max(*q)),
    );
    let (ax, ay, aw, ah) = (area.0 as f32, area.1 as f32, area.2 as f32, area.3 as f32);
    let ext = (hi - lo).max(Vec2::splat(1e-12));
    let scale = 0.94 * (aw / ext.x).min(ah / ext.y);
    let centre = (lo + hi) * 0.5;
    let mid = Vec2::new(ax + aw * 0.5, ay + ah * 0.5);
    // Random samples leave gaps wider than δ, the median spacing; 1.4δ closes most.
    let radius = (1.4 * s.delta * scale).clamp(1.0, 8.0);
    // Light from over the viewer's left shoulder; two-sided, as normals may face away.
    let light = (back * 2.0 + up - right).normalize();
    for i in 0..n {
        let q = (uv[i] - centre) * scale;
        let (cx, cy) = (mid.x + q.x, mid.y - q.y);
        let d = s.positions[i].dot(back);
        let shade = s
            .normals
            .map_or(1.0, |nr| 0.35 + 0.65 * nr[i].dot(light).abs());
        let c = s.colors[i].map(|v| (v as f32 * shade).round().clamp(0.0, 255.0) as u8);
        let r = if s.emphasise.is_some_and(|e| e[i]) {
            radius * 1.6
        } else {
            radius
        };
        let r2 = r * r;
        let (x0, x1) = (
            (cx - r).floor().max(0.0),
            (cx + r).ceil().min(w as f32 - 1.0),
        );
        let (y0, y1) = (
            (cy - r).floor().max(0.0),
            (cy + r).ceil().min(h as f32 - 1.0),
        );
        if x0 > x1 || y0 > y1 {
            continue;
        }
        for y in y0 as usize..=y1 as usize {
            let dy = y as f32 + 0.5 - cy;
            for x in x0 as usize..=x1 as usize {
                let dx = x as f32 + 0.5 - cx;
                if dx * dx + dy * dy > r2 {
                    continue;
                }
                let k = y * w + x;
                if d > depth[k] {
                    depth[k] = d;
                    rgba[k * 4..k * 4 + 3].copy_from_slice(&c);
                }
            }
        }
    }
    rgba
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearer_point_wins_whatever_the_drawing_order() {
        let positions = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.0, 0.0, 1.0)];
        let red = [255, 0, 0];
        let blue = [0, 0, 255];
        let pixel_at_centre = |colors: &[[u8; 3]], pos: &[Vec3]| {
            let s = Splats {
                positions: pos,
                colors,
                normals: None,
                emphasise: None,
                delta: 1.0,
            };
            let img = splat(&s, View::Top, 21, 21, (0, 0, 21, 21));
            let k = (10 * 21 + 10) * 4;
            [img[k], img[k + 1], img[k + 2]]
        };
        // Seen from the top, z = 1 is nearer.
        assert_eq!(pixel_at_centre(&[red, blue], &positions), blue);
        let swapped = [positions[1], positions[0]];
        assert_eq!(pixel_at_centre(&[blue, red], &swapped), blue);
    }
}
