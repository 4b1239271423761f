//! The picture's key, drawn with tiny-skia: a colour bar with its range, or colour swatches,
//! and a caption; text in the public-domain 8×8 font of `font8x8`, scaled 2×.

use font8x8::{UnicodeFonts, BASIC_FONTS};
use tiny_skia::{Paint, Pixmap, Rect, Transform};

/// Width in pixels of the key column on the right.
pub const KEY_WIDTH: u32 = 190;
/// Pixels per glyph cell (8×8 font at 2×).
const GLYPH: u32 = 16;

/// What the key shows.
#[derive(Debug, Clone)]
pub enum Key {
    /// A continuous map: title, label at the bottom and the top, and the map itself.
    Bar {
        /// What the colours measure.
        title: String,
        /// Label of the lowest value.
        lo: String,
        /// Label of the highest value.
        hi: String,
        /// Colour at t in [0,1].
        map: fn(f32) -> [u8; 3],
    },
    /// Categories: a title and (label, colour) pairs.
    Swatches {
        /// What the colours mean.
        title: String,
        /// Label and colour of each entry.
        entries: Vec<(String, [u8; 3])>,
    },
}

fn paint(c: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(c[0], c[1], c[2], 255);
    p.anti_alias = false;
    p
}

fn rect(pm: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, c: [u8; 3]) {
    if let Some(r) = Rect::from_xywh(x, y, w, h) {
        pm.fill_rect(r, &paint(c), Transform::identity(), None);
    }
}

/// Draws `text` with its top-left corner at (x, y); characters outside ASCII print as '?'.
pub fn text(pm: &mut Pixmap, x: u32, y: u32, text: &str, c: [u8; 3]) {
    let px = (GLYPH / 8) as f32;
    for (k, ch) in text.chars().enumerate() {
        let glyph = BASIC_FONTS
            .get(ch)
            .or_else(|| BASIC_FONTS.get('?'))
            .unwrap_or([0; 8]);
        let gx = x + k as u32 * GLYPH;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    let (fx, fy) = (gx as f32 + col as f32 * px, y as f32 + row as f32 * px);
                    rect(pm, fx, fy, px, px, c);
                }
            }
        }
    }
}

/// Draws `key` in the right-hand column and `caption` along the bottom.
pub fn draw(pm: &mut Pixmap, key: &Key, caption: &str) {
    let (w, h) = (pm.width(), pm.height());
    let x0 = w.saturating_sub(KEY_WIDTH) + 12;
    let ink = [30, 30, 30];
    match key {
        Key::Bar { title, lo, hi, map } => {
            text(pm, x0, 16, title, ink);
            let (top, bottom) = (52.0, (h as f32 - 60.0).max(80.0));
            let steps = (bottom - top) as u32;
            for s in 0..steps {
                let t = 1.0 - s as f32 / steps.max(1) as f32;
                rect(pm, x0 as f32, top + s as f32, 28.0, 1.0, map(t));
            }
            text(pm, x0 + 38, top as u32, hi, ink);
            text(pm, x0 + 38, bottom as u32 - GLYPH, lo, ink);
        }
        Key::Swatches { title, entries } => {
            text(pm, x0, 16, title, ink);
            for (k, (label, c)) in entries.iter().enumerate() {
                let y = 52 + k as u32 * (GLYPH + 10);
                if y + GLYPH > h.saturating_sub(40) {
                    break;
                }
                rect(pm, x0 as f32, y as f32, GLYPH as f32, GLYPH as f32, *c);
                text(pm, x0 + GLYPH + 10, y, label, ink);
            }
        }
    }
    text(pm, 12, h.saturating_sub(GLYPH + 10), caption, [90, 90, 90]);
}
