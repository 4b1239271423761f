//! `crease project`: every point onto the MLS proxy surface (Algorithm 1).

use super::args::StageIo;
use super::CliError;
use crate::core::progress::Progress;
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease project`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// MLS kernel radius in δ.
    #[arg(long, default_value_t = defaults::mls_radius())]
    radius: f32,
}

/// Runs the `project` stage (normals first when the input has none).
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    a.io.apply(Stage::Project { radius: a.radius }, progress)
}
