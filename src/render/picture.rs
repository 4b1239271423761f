//! One picture of a cloud: colours from the chosen field, splatted, with the key, as PNG.

use glam::Vec3;
use thiserror::Error;
use tiny_skia::{IntSize, Pixmap};

use super::colormap::{self, Coloring};
use super::legend::{self, Key, KEY_WIDTH};
use super::splat::{splat, Splats};
use super::view::View;
use crate::core::cloud::PointCloud;
use crate::core::spatial::{delta, KdTree};

/// Errors from rendering.
#[derive(Debug, Error, PartialEq)]
pub enum RenderError {
    /// The colouring needs a column the cloud lacks.
    #[error("--color {coloring} needs the '{column}' column, which this cloud lacks; run the stage that adds it first (or pick another --color)")]
    MissingColumn {
        /// The colouring asked for.
        coloring: &'static str,
        /// The column it reads.
        column: &'static str,
    },
    /// `normal` colouring on a cloud without normals.
    #[error("--color normal needs normals; run `crease normals` first")]
    NoNormals,
    /// `d2m` colouring without distances.
    #[error("--color d2m needs a reference mesh: pass --reference MESH")]
    NoReference,
    /// The size is out of range.
    #[error("picture size {width}x{height} is out of range; use 320..8192 by 160..8192")]
    BadSize {
        /// Width asked for.
        width: u32,
        /// Height asked for.
        height: u32,
    },
    /// The cloud has no points.
    #[error("the cloud has no points to draw")]
    Empty,
    /// PNG encoding failed.
    #[error("cannot encode the PNG: {0}")]
    Encode(String),
}

impl RenderError {
    /// A stable kebab-case code.
    pub fn code(&self) -> &'static str {
        match self {
            RenderError::MissingColumn { .. } | RenderError::NoNormals => "missing-attribute",
            RenderError::NoReference => "missing-reference",
            RenderError::BadSize { .. } => "bad-parameter",
            RenderError::Empty => "invalid-cloud",
            RenderError::Encode(_) => "render-failed",
        }
    }
}

/// How to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// What colours the points.
    pub color: Coloring,
    /// Where the camera looks from.
    pub view: View,
    /// Picture width in pixels.
    pub width: u32,
    /// Picture height in pixels.
    pub height: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            color: Coloring::Height,
            view: View::Iso,
            width: 1024,
            height: 768,
        }
    }
}

/// The colouring a cloud shows best: its sharpness, else its patches, else its edge points,
/// else its normals, else height.
pub fn auto_coloring(cloud: &PointCloud) -> Coloring {
    [Coloring::Sharpness, Coloring::Patch, Coloring::Edge]
        .into_iter()
        .find(|c| c.column().is_some_and(|n| cloud.attribute(n).is_some()))
        .unwrap_or(if cloud.normals.is_some() {
            Coloring::Normal
        } else {
            Coloring::Height
        })
}

/// δ from at most 50,000 evenly strided points, scaled back to the whole cloud.
fn spacing(positions: &[Vec3]) -> f32 {
    let stride = positions.len().div_ceil(50_000).max(1);
    let sub: Vec<Vec3> = positions.iter().step_by(stride).copied().collect();
    delta(&sub, &KdTree::new(&sub)) / (stride as f32).sqrt()
}

fn name(c: Coloring) -> &'static str {
    match c {
        Coloring::Sharpness => "sharpness",
        Coloring::Patch => "patch",
        Coloring::D2m => "d2m",
        Coloring::Edge => "edge",
        Coloring::Normal => "normal",
        Coloring::Height => "height",
    }
}

fn column(cloud: &PointCloud, c: Coloring) -> Result<&crate::core::cloud::AttrData, RenderError> {
    let col = c.column().unwrap_or("");
    cloud.attribute(col).ok_or(RenderError::MissingColumn {
        coloring: name(c),
        column: col,
    })
}

/// Colours and key for `cloud` under `opts`; `d2m` holds distances to a reference mesh in
/// input units (for [`Coloring::D2m`]).
fn colours(
    cloud: &PointCloud,
    c: Coloring,
    d2m: Option<&[f32]>,
    delta: f32,
) -> Result<(Vec<[u8; 3]>, Key), RenderError> {
    let n = cloud.len();
    Ok(match c {
        Coloring::Sharpness => {
            let a = column(cloud, c)?;
            let cols = (0..n).map(|i| colormap::viridis(a.get_f32(i))).collect();
            let key = Key::Bar {
                title: "sharpness".into(),
                lo: "0".into(),
                hi: "1".into(),
                map: colormap::viridis,
            };
            (cols, key)
        }
        Coloring::Patch => {
            let a = column(cloud, c)?;
            let ids: Vec<u32> = (0..n).map(|i| a.get_f32(i) as u32).collect();
            let mut counts: std::collections::BTreeMap<u32, usize> = Default::default();
            for id in &ids {
                *counts.entry(*id).or_default() += 1;
            }
            let mut by_size: Vec<(u32, usize)> = counts.iter().map(|(k, v)| (*k, *v)).collect();
            by_size.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let mut entries: Vec<(String, [u8; 3])> = by_size
                .iter()
                .take(8)
                .map(|(id, k)| (format!("{id}: {k}"), colormap::categorical(*id)))
                .collect();
            if by_size.len() > 8 {
                entries.push((format!("+{} more", by_size.len() - 8), [255, 255, 255]));
            }
            let key = Key::Swatches {
                title: format!("{} patches", by_size.len()),
                entries,
            };
            (ids.into_iter().map(colormap::categorical).collect(), key)
        }
        Coloring::Edge => {
            let a = column(cloud, c)?;
            let cols = (0..n)
                .map(|i| {
                    if a.get_f32(i) >= 0.5 {
                        colormap::RED
                    } else {
                        colormap::GREY
                    }
                })
                .collect();
            let key = Key::Swatches {
                title: "points".into(),
                entries: vec![
                    ("surface".into(), colormap::GREY),
                    ("on an edge".into(), colormap::RED),
                ],
            };
            (cols, key)
        }
        Coloring::Normal => {
            let nr = cloud.normals.as_ref().ok_or(RenderError::NoNormals)?;
            let key = Key::Swatches {
                title: "normal".into(),
                entries: vec![
                    ("+x".into(), colormap::normal_rgb(Vec3::X)),
                    ("+y".into(), colormap::normal_rgb(Vec3::Y)),
                    ("+z".into(), colormap::normal_rgb(Vec3::Z)),
                ],
            };
            (nr.iter().map(|v| colormap::normal_rgb(*v)).collect(), key)
        }
        Coloring::D2m => {
            let d = d2m.ok_or(RenderError::NoReference)?;
            const TOP: f32 = 3.0;
            let cols = d
                .iter()
                .map(|v| colormap::viridis(v / delta.max(1e-30) / TOP))
                .collect();
            let key = Key::Bar {
                title: "D2M / delta".into(),
                lo: "0".into(),
                hi: format!("{TOP}+"),
                map: colormap::viridis,
            };
            (cols, key)
        }
        Coloring::Height => {
            let (lo, hi) = (0..n).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), i| {
                let z = cloud.world(i).z;
                (lo.min(z), hi.max(z))
            });
            let span = (hi - lo).max(1e-30);
            let cols = (0..n)
                .map(|i| colormap::viridis(((cloud.world(i).z - lo) / span) as f32))
                .collect();
            let key = Key::Bar {
                title: "height (z)".into(),
                lo: label(lo),
                hi: label(hi),
                map: colormap::viridis,
            };
            (cols, key)
        }
    })
}

/// A value in at most 8 characters, to fit the key: 3 decimals, trailing zeros dropped, or
/// scientific notation for large magnitudes.
fn label(v: f64) -> String {
    if v.abs() >= 1e5 {
        return format!("{v:.2e}");
    }
    let int_digits = format!("{}", v.abs().trunc() as u64).len();
    let sign = usize::from(v < 0.0);
    let decimals = 3.min(8usize.saturating_sub(int_digits + sign + 1));
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    s.to_string()
}

/// Renders `cloud` as PNG bytes; the same cloud and options give the same bytes.
pub fn render(
    cloud: &PointCloud,
    opts: &RenderOptions,
    d2m: Option<&[f32]>,
) -> Result<Vec<u8>, RenderError> {
    let (w, h) = (opts.width, opts.height);
    if !(320..=8192).contains(&w) || !(160..=8192).contains(&h) {
        return Err(RenderError::BadSize {
            width: w,
            height: h,
        });
    }
    if cloud.is_empty() {
        return Err(RenderError::Empty);
    }
    let delta = spacing(&cloud.positions);
    let (cols, key) = colours(cloud, opts.color, d2m, delta)?;
    let emphasise: Option<Vec<bool>> = (opts.color == Coloring::Edge).then(|| {
        let a = cloud.attribute("edge");
        (0..cloud.len())
            .map(|i| a.is_some_and(|a| a.get_f32(i) >= 0.5))
            .collect()
    });
    let s = Splats {
        positions: &cloud.positions,
        colors: &cols,
        normals: cloud.normals.as_deref(),
        emphasise: emphasise.as_deref(),
        delta,
    };
    let area = (8, 8, w - KEY_WIDTH - 16, h - 48);
    let rgba = splat(&s, opts.view, w, h, area);
    let size = IntSize::from_wh(w, h).ok_or(RenderError::BadSize {
        width: w,
        height: h,
    })?;
    let mut pm = Pixmap::from_vec(rgba, size).ok_or(RenderError::BadSize {
        width: w,
        height: h,
    })?;
    let caption = format!(
        "{}, {} points, {:?} view",
        name(opts.color),
        cloud.len(),
        opts.view
    )
    .to_lowercase();
    legend::draw(&mut pm, &key, &caption);
    pm.encode_png()
        .map_err(|e| RenderError::Encode(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::cloud::AttrData;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;

    fn sphere() -> PointCloud {
        let mut c = sample_uniform(&shapes::icosphere(1.0, 3), 3000, 1);
        let s: Vec<f32> = c.positions.iter().map(|p| p.z.max(0.0)).collect();
        c.set_attribute("sharpness", AttrData::F32(s)).unwrap();
        c
    }

    #[test]
    fn pictures_are_deterministic_png_and_differ_by_view_and_colouring() {
        let c = sphere();
        let o = RenderOptions {
            color: Coloring::Sharpness,
            ..Default::default()
        };
        let a = render(&c, &o, None).unwrap();
        assert_eq!(&a[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(a, render(&c, &o, None).unwrap());
        let top = render(
            &c,
            &RenderOptions {
                view: View::Top,
                ..o
            },
            None,
        )
        .unwrap();
        assert_ne!(a, top);
        let nrm = render(
            &c,
            &RenderOptions {
                color: Coloring::Normal,
                ..o
            },
            None,
        )
        .unwrap();
        assert_ne!(a, nrm);
    }

    #[test]
    fn key_labels_fit_eight_characters() {
        for v in [
            323.987,
            -291.981_43,
            0.0,
            1.5,
            5_400_000.123,
            -1e-4,
            99_999.999,
        ] {
            assert!(label(v).len() <= 8, "{v}: {}", label(v));
        }
        assert_eq!(label(323.9870), "323.987");
        assert_eq!(label(2.0), "2");
    }

    #[test]
    fn missing_inputs_name_the_fix() {
        let c = sphere();
        let o = |color| RenderOptions {
            color,
            ..Default::default()
        };
        let e = render(&c, &o(Coloring::Patch), None).unwrap_err();
        assert_eq!(e.code(), "missing-attribute");
        assert!(e.to_string().contains("'patch'"));
        assert_eq!(
            render(&c, &o(Coloring::D2m), None).unwrap_err(),
            RenderError::NoReference
        );
        let big = RenderOptions {
            width: 100_000,
            ..Default::default()
        };
        assert_eq!(render(&c, &big, None).unwrap_err().code(), "bad-parameter");
        assert_eq!(auto_coloring(&c), Coloring::Sharpness);
    }
}
