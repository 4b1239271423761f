//! `crease normals`: oriented PCA normals.

use super::args::StageIo;
use super::CliError;
use crate::core::progress::Progress;
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease normals`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// Neighbours per normal.
    #[arg(long, default_value_t = defaults::k())]
    k: usize,
}

/// Runs the `normals` stage.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    a.io.apply(Stage::Normals { k: a.k }, progress)
}
