//! `crease smooth`: feature-aware smoothing that keeps sharp edges and places points on them.

use super::args::StageIo;
use super::CliError;
use crate::core::progress::Progress;
use crate::features::smooth::{Fit, Method};
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease smooth`. The output holds the input points in input order, then
/// the points placed on edges (`edge` = 1). The barrier methods use the input's `sharpness`
/// if present.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// Smoothing radius R in δ.
    #[arg(long, default_value_t = defaults::smooth_radius())]
    radius: f32,
    /// Sharpness model of the barrier methods, used when the input has no `sharpness`.
    #[arg(long, default_value_t = defaults::model())]
    model: String,
    /// How the surface near edges is found: `sheets` fits one surface per side and reads no
    /// sharpness; the others are barrier methods that cut neighbours at the sharpness field.
    #[arg(long, value_enum, default_value_t = Method::default())]
    method: Method,
    /// Smoothing passes [default: 2 with sheets, after a first pass that only takes each point's
    /// normal from its sheets; then it refits near-edge points twice over 4R and makes one
    /// closing pass; 2 with the others].
    #[arg(long)]
    iterations: Option<usize>,
    /// Surface fitted to each point's weighted neighbours.
    #[arg(long, value_enum, default_value_t = Fit::default())]
    fit: Fit,
    /// Rings and spokes of the kernel's radial grid (4 to 64).
    #[arg(long, default_value_t = defaults::kernel_grid())]
    grid: usize,
    /// Barrier sharpness s_min.
    #[arg(long, default_value_t = defaults::s_min())]
    s_min: f32,
    /// Do not add points on the edges.
    #[arg(long)]
    no_edge_points: bool,
}

/// Runs the `smooth` stage.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Smooth {
        radius: a.radius,
        method: a.method,
        iterations: a.iterations,
        place_edges: !a.no_edge_points,
        fit: a.fit,
        grid: a.grid,
        s_min: a.s_min,
        model: a.model,
    };
    a.io.apply(stage, progress)
}
