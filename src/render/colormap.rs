//! What colours a point: a field through a perceptual colour map, a category, or the normal.

use glam::Vec3;

/// Which per-point quantity colours the picture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Coloring {
    /// The `sharpness` column, 0–1, viridis.
    Sharpness,
    /// The `patch` column, one colour per patch.
    Patch,
    /// Distance to a reference mesh in δ, 0–3δ, viridis (needs the mesh).
    D2m,
    /// Points placed on edges (`edge` = 1) in red over grey.
    Edge,
    /// The normal as RGB (x, y, z mapped from −1..1 to 0..255).
    Normal,
    /// Height (z), viridis over the cloud's range.
    Height,
}

impl Coloring {
    /// The column this colouring reads, if any.
    pub fn column(self) -> Option<&'static str> {
        match self {
            Coloring::Sharpness => Some("sharpness"),
            Coloring::Patch => Some("patch"),
            Coloring::Edge => Some("edge"),
            Coloring::D2m | Coloring::Normal | Coloring::Height => None,
        }
    }
}

/// Viridis sampled at nine stops (matplotlib's table), linearly interpolated.
const VIRIDIS: [[f32; 3]; 9] = [
    [68.0, 1.0, 84.0],
    [71.0, 44.0, 122.0],
    [59.0, 81.0, 139.0],
    [44.0, 113.0, 142.0],
    [33.0, 144.0, 141.0],
    [39.0, 173.0, 129.0],
    [92.0, 200.0, 99.0],
    [170.0, 220.0, 50.0],
    [253.0, 231.0, 37.0],
];

/// Viridis at `t` in [0,1] (clamped).
pub fn viridis(t: f32) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f32;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|k| (a[k] + (b[k] - a[k]) * f).round() as u8)
}

/// A distinct colour for category `id`: hues a golden angle apart.
pub fn categorical(id: u32) -> [u8; 3] {
    let h = (id as f32 * 0.618_034).fract();
    let (s, v) = (0.65, 0.9);
    let k = |n: f32| {
        let k = (n + h * 6.0) % 6.0;
        v - v * s * k.min(4.0 - k).clamp(0.0, 1.0)
    };
    [k(5.0), k(3.0), k(1.0)].map(|c| (c * 255.0).round() as u8)
}

/// Grey for surface points.
pub const GREY: [u8; 3] = [170, 170, 170];
/// Red for points placed on edges.
pub const RED: [u8; 3] = [220, 40, 40];

/// The normal `n` as RGB.
pub fn normal_rgb(n: Vec3) -> [u8; 3] {
    (n * 0.5 + 0.5)
        .clamp(Vec3::ZERO, Vec3::ONE)
        .to_array()
        .map(|c| (c * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_runs_dark_purple_to_yellow_and_clamps() {
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(f32::NAN), viridis(0.0));
        // Brightness rises monotonically: readable in greyscale.
        let luma = |c: [u8; 3]| 0.3 * c[0] as f32 + 0.59 * c[1] as f32 + 0.11 * c[2] as f32;
        let l: Vec<f32> = (0..=20).map(|i| luma(viridis(i as f32 / 20.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn neighbouring_categories_get_distinct_colours() {
        for id in 0..50 {
            let (a, b) = (categorical(id), categorical(id + 1));
            let d: i32 = (0..3).map(|k| (a[k] as i32 - b[k] as i32).abs()).sum();
            assert!(d > 60, "{id}: {a:?} vs {b:?}");
        }
    }
}
