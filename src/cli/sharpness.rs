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
    /// Refine the field from each point's faces (the default; kept so that older scripts run).
    #[arg(long, overrides_with = "no_refine")]
    refine: bool,
    /// The network's output alone: no refinement from the faces (by default each point's s
    /// comes from its distance to the crease of its neighbourhood's two faces, and is 0 where
    /// the neighbourhood is one face).
    #[arg(long, overrides_with = "refine")]
    no_refine: bool,
}

/// Runs the `sharpness` stage; the output adds `sharpness`.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Sharpness {
        model: a.model,
        radius: a.radius,
        refine: !a.no_refine,
    };
    a.io.apply(stage, progress)
}
