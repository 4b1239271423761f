//! `crease segment`: smooth patches bounded by sharp edges (adds `patch`).

use super::args::StageIo;
use super::CliError;
use crate::core::progress::Progress;
use crate::features::segment::SegmentMethod;
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease segment`. Uses the input's `sharpness` if present.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// Joining rule.
    #[arg(long, value_enum, default_value_t = SegmentMethod::default())]
    method: SegmentMethod,
    /// Flood-fill radius in δ.
    #[arg(long, default_value_t = defaults::segment_radius())]
    radius: f32,
    /// Patches with fewer points are merged into their neighbours.
    #[arg(long, default_value_t = defaults::min_patch())]
    min_patch: usize,
    /// Sharpness model, used when the input has no `sharpness`.
    #[arg(long, default_value_t = defaults::model())]
    model: String,
}

/// Runs the `segment` stage.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Segment {
        method: a.method,
        radius: a.radius,
        min_patch: a.min_patch,
        model: a.model,
    };
    a.io.apply(stage, progress)
}
