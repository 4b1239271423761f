//! Pictures of clouds: splatted points coloured by a field, with a colour bar or legend, as
//! deterministic PNG (`crease render`, `GET /v1/jobs/{id}/preview.png`).

pub mod colormap;
pub mod legend;
pub mod picture;
pub mod splat;
pub mod view;

pub use colormap::Coloring;
pub use picture::{render, RenderError, RenderOptions};
pub use view::View;
