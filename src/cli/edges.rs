//! `crease edges`: the edge graph of sharp features, as PLY (vertex + edge) or OBJ (`l`).

use super::args::{flag_error, StageIo};
use super::CliError;
use crate::core::progress::Progress;
use crate::features::edges::EdgeMethod;
use crate::io;
use crate::pipeline::{defaults, Stage};

/// Arguments of `crease edges`. `creases` links the input's edge points (`edge` = 1) if it
/// has them; `trace` uses the input's `sharpness` if present.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    io: StageIo,
    /// How the graph is built: the edge points of the default smoothing linked along the
    /// creases, or Algorithm 5 along the ridges of the sharpness field.
    #[arg(long, value_enum, default_value_t = EdgeMethod::default())]
    method: EdgeMethod,
    /// Step length r_n in δ (`trace`).
    #[arg(long, default_value_t = defaults::step())]
    step: f32,
    /// Sharpness threshold for edge points (`trace`).
    #[arg(long, default_value_t = defaults::threshold())]
    threshold: f32,
    /// Sharpness model, used by `trace` when the input has no `sharpness`.
    #[arg(long, default_value_t = defaults::model())]
    model: String,
}

/// Runs the `edges` stage and writes the graph.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let stage = Stage::Edges {
        method: a.method,
        step: a.step,
        threshold: a.threshold,
        model: a.model,
    };
    stage.validate().map_err(flag_error)?;
    let output = &a.io.output;
    let ext = output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("ply" | "obj")) {
        return Err(CliError::Usage(format!(
            "{}: the edge graph is written as .ply or .obj",
            output.display()
        )));
    }
    let r = a.io.run(stage, progress)?;
    let Some(g) = r.graph else {
        return Err(CliError::Service("the edges stage gave no graph".into()));
    };
    let bytes = if ext.as_deref() == Some("obj") {
        g.to_obj().into_bytes()
    } else {
        g.to_ply(a.io.ascii)
    };
    io::write_atomic(output, &bytes)?;
    eprintln!(
        "{}: {} vertices ({} corners), {} segments, {} graph edges",
        output.display(),
        g.points.len(),
        g.corner.iter().filter(|&&c| c).count(),
        g.edges.len(),
        g.chains().len()
    );
    Ok(())
}
