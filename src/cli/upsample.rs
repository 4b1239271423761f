//! `crease upsample`: super-resolution by heightmap translation (thesis §5.2).

use super::args::{flag_error, StageIo};
use super::CliError;
use crate::core::progress::Progress;
use crate::features::upsample::Mode;
use crate::io::stream::Sink;
use crate::io::stream::Source;
use crate::io::WriteOptions;
use crate::pipeline::tiled::Scratch;
use crate::pipeline::{self, defaults, Stage};

/// Arguments of `crease upsample`. The output holds the input points in input order, then the
/// new points, all with normals.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// Sampling pattern: smooth (r = 4δ, 16 new points per point), even (r = 8δ, 16), superdense
    /// (r = 4δ, 256).
    #[arg(long, value_enum, default_value_t = Mode::default())]
    mode: Mode,
    /// Exact total instead of the mode's pattern: the output holds N × the input's points.
    #[arg(long, value_name = "N")]
    factor: Option<usize>,
    /// Give the new points a `sharpness` too: the input's field (computed first when it has
    /// none) carried to them and, where it puts an edge near, the distance to the crease of
    /// the new cloud's faces.
    #[arg(long)]
    sharpness: bool,
    /// Super-resolution model.
    #[arg(long, default_value_t = defaults::upsample_model())]
    model: String,
    /// Sharpness model, used with --sharpness for the input when it has no `sharpness`.
    #[arg(long, default_value_t = defaults::model())]
    sharpness_model: String,
    /// Points per tile: a binary PLY or .bin input with normals and more points than this is
    /// read and upsampled tile by tile, in flat memory (same output); 0 reads it whole.
    #[arg(long, value_name = "POINTS", default_value_t = pipeline::tiled::TILE_POINTS)]
    tile: u64,
}

/// Runs the `upsample` stage. Without `--sharpness` the output is written batch by batch as it
/// is made, so a large output is never held in memory.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Upsample {
        mode: a.mode,
        factor: a.factor,
        sharpness: a.sharpness,
        model: a.model,
        sharpness_model: a.sharpness_model,
    };
    if !pipeline::streams(&stage) {
        // With --sharpness the field is refined on the whole new cloud, so that path holds it.
        return a.io.apply(stage, progress);
    }
    stage.validate().map_err(flag_error)?;
    let opts = WriteOptions {
        ascii: a.io.ascii,
        ..Default::default()
    };
    // Opened first, so a bad output name fails before the work.
    let mut sink = Sink::create(&a.io.output, &opts)?;
    let read = a.io.read.read_options();
    let open = || Source::open_chunked(&a.io.input, &read);
    let mut src = open()?;
    if pipeline::tiled::worth_tiling(&mut src, a.tile)? {
        let scratch = Scratch::beside(&a.io.output)?;
        let (r, _) =
            pipeline::upsample_tiled(open, &stage, a.tile, scratch.path(), progress, |chunk| {
                sink.write(chunk).map_err(CliError::from)
            })?;
        sink.finish()?;
        if r.short > 0 {
            eprintln!(
                "note: {} isolated points had neighbours beyond their tile's halo; the new points near them may differ slightly from a run with --tile 0",
                r.short
            );
        }
        return Ok(());
    }
    // A file read whole is not read twice.
    let cloud = match src.into_whole() {
        Some(c) => c,
        None => a.io.read.read(&a.io.input)?,
    };
    pipeline::upsample_streamed(cloud, &stage, progress, |chunk| {
        sink.write(chunk).map_err(CliError::from)
    })?;
    sink.finish()?;
    Ok(())
}
