//! `crease convert`: between cloud formats, chosen by extension. Streams chunk by chunk, so
//! scanner files of any size convert in bounded memory; LAS/LAZ to LAS/LAZ copies every
//! record unchanged (all fields, VLRs and the coordinate grid).

use std::path::PathBuf;

use super::{CliError, InputArgs};
use crate::core::progress::Progress;
use crate::io::las;
use crate::io::stream::{Sink, Source};
use crate::io::{self, BinLayout, Format, IoError, WriteOptions};

/// Arguments of `crease convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud.
    input: PathBuf,
    /// Output cloud (.ply, .bin, .xyz, .las, .laz).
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
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let opts = WriteOptions {
        ascii: a.ascii,
        layout: a.out_layout.unwrap_or(a.read.layout),
    };
    let mut src = Source::open(&a.input, &a.read.read_options())?;
    let total = src.announced().unwrap_or(0).max(1) as f32;
    let out_fmt = io::format_of(&a.output);
    if let (Some(l), Some(f @ (Format::Las | Format::Laz))) = (src.as_las(), out_fmt) {
        let tmp = a.output.with_extension("crease-tmp");
        let write_err = |source| IoError::Write {
            path: a.output.clone(),
            source,
        };
        let file = std::fs::File::create(&tmp).map_err(write_err)?;
        let copied = las::copy(l, las::file_writer(file), f == Format::Laz, |n| {
            progress.report("converting", n as f32 / total)
        });
        let done = copied
            .map_err(|message| IoError::Malformed {
                path: a.input.clone(),
                message,
            })
            .and_then(|w| {
                let f = w.into_inner().map_err(|e| write_err(e.into_error()))?;
                f.sync_all().map_err(write_err)?;
                std::fs::rename(&tmp, &a.output).map_err(write_err)
            });
        if done.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        return Ok(done?);
    }
    let mut sink = Sink::create(&a.output, &opts)?.with_grid_step(src.grid_step());
    let mut done = 0usize;
    while let Some(chunk) = src.next_chunk()? {
        sink.write(&chunk)?;
        done += chunk.len();
        progress.report("converting", done as f32 / total);
    }
    sink.finish()?;
    progress.report("converting", 1.0);
    Ok(())
}
