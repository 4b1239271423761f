//! `crease convert`: between cloud formats, chosen by extension.

use std::path::PathBuf;

use super::{CliError, InputArgs};
use crate::io::{self, BinLayout, WriteOptions};

/// Arguments of `crease convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud.
    input: PathBuf,
    /// Output cloud.
    output: PathBuf,
    /// Write ASCII PLY.
    #[arg(long)]
    ascii: bool,
    #[command(flatten)]
    read: InputArgs,
    /// Record layout of .bin output (default: the input layout).
    #[arg(long, value_enum)]
    out_layout: Option<BinLayout>,
}

/// Reads the input and writes it in the output's format.
pub fn run(a: Args) -> Result<(), CliError> {
    let cloud = a.read.read(&a.input)?;
    let opts = WriteOptions {
        ascii: a.ascii,
        layout: a.out_layout.unwrap_or(a.read.layout),
    };
    io::write_cloud(&a.output, &cloud, &opts)?;
    Ok(())
}
