//! `crease sharpness`: the sharpness field from a CNN model.

use super::args::StageIo;
use super::CliError;
use crate::core::progress::Progress;
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease sharpness`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// Model name from models/manifest.json.
    #[arg(long, default_value_t = defaults::model())]
    model: String,
    /// Neighbourhood radius in δ.
    #[arg(long, default_value_t = defaults::sharpness_radius())]
    radius: f32,
    /// Recompute the field near creases from each point's distance to the crease of its two
    /// faces, across its own face (where the model gives at least 0.3).
    #[arg(long)]
    refine: bool,
}

/// Runs the `sharpness` stage; the output adds `sharpness`.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Sharpness {
        model: a.model,
        radius: a.radius,
        refine: a.refine,
    };
    a.io.apply(stage, progress)
}
