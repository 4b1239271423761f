//! The `crease` command line: one module per command, each with its arguments and its `run`.
//! Stage commands parse their flags into a [`crate::pipeline::Stage`], so the CLI and the
//! service share every default and range.

mod args;
mod convert;
mod dataset;
mod edges;
mod eval;
mod eval_sharpness;
mod eval_upsample;
mod info;
mod normals;
#[cfg(feature = "service")]
mod openapi;
mod probe;
pub mod progress;
mod project;
mod render;
mod sample;
mod segment;
#[cfg(feature = "service")]
mod serve;
mod shapes;
mod sharpness;
mod smooth;
pub mod submit;
mod upsample;

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use thiserror::Error;

use crate::core::mesh::MeshError;
use crate::io::IoError;
use crate::pipeline::PipelineError;

pub use args::{InputArgs, SampleArgs};

/// Errors reported by the CLI, each mapped to an exit code.
#[derive(Debug, Error)]
pub enum CliError {
    /// Bad input file.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Bad reference mesh.
    #[error("{path}: {source}")]
    Mesh {
        /// The mesh file.
        path: PathBuf,
        /// What is wrong with it.
        source: MeshError,
    },
    /// Bad arguments.
    #[error("{0}")]
    Usage(String),
    /// A stage failed.
    #[error(transparent)]
    Stage(#[from] PipelineError),
    /// The service failed.
    #[error("{0}")]
    Service(String),
    /// A submission did not succeed.
    #[error(transparent)]
    Submit(#[from] submit::SubmitError),
}

impl CliError {
    /// Exit code: 2 for bad input or usage, 1 for failures inside a stage.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Stage(e) if e.is_usage() => 2,
            CliError::Stage(_) | CliError::Service(_) => 1,
            CliError::Submit(e) => e.exit_code(),
            _ => 2,
        }
    }
}

/// Fine-feature recovery for scanned point clouds.
#[derive(Debug, Parser)]
#[command(name = "crease", version, about)]
pub struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    /// No progress bars (they are drawn on stderr only when it is a terminal).
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print point count, attributes, bounding box and δ.
    Info(info::Args),
    /// Convert between cloud formats (chosen by extension).
    Convert(convert::Args),
    /// Compute oriented PCA normals.
    Normals(normals::Args),
    /// Sample points with normals on a mesh.
    Sample(sample::SampleCmd),
    /// Move every point onto the MLS proxy surface (Algorithm 1).
    Project(project::Args),
    /// Compute the sharpness field with a CNN model.
    Sharpness(sharpness::Args),
    /// Feature-aware smoothing that keeps sharp edges and places points on them (§3.3).
    Smooth(smooth::Args),
    /// Segment the surface into smooth patches (adds `patch`, §3.3.3).
    Segment(segment::Args),
    /// Super-resolution (§5.2): new points read off dense heightmaps an image network predicts
    /// from each point's sparse one; the input points first, then the new ones, with normals.
    Upsample(upsample::Args),
    /// Extract the edge graph of sharp features (§3.3.4): PLY (vertex + edge) or OBJ (`l`).
    Edges(edges::Args),
    /// Generate a training or evaluation shape with exact ground-truth sharpness.
    Synth(sample::SynthCmd),
    /// Write a training dataset (NPY tensors plus meta.json).
    Dataset(dataset::Args),
    /// Run the HTTP job service.
    #[cfg(feature = "service")]
    Serve(serve::ServeArgs),
    /// Submit a cloud to a running service, follow its progress, download the result.
    Submit(submit::Args),
    /// Write the service's OpenAPI document (regenerates openapi/openapi.json).
    #[cfg(feature = "service")]
    Openapi(openapi::Args),
    /// Write the procedural reference meshes (cube, sphere, torus) as OBJ files into a folder.
    Shapes(shapes::Args),
    /// Exit 0 if GET URL answers 2xx (container health checks).
    Probe(probe::Args),
    /// D2M, Hausdorff and Chamfer distance against a reference mesh (§6.2).
    Eval(eval::Args),
    /// Score sharpness fields against exact feature curves: recall and FPR at s ≥ 0.75, RMSE,
    /// SSE ratio, per shape and noise level, models and the PCA baseline side by side.
    EvalSharpness(eval_sharpness::Args),
    /// Score upsampling by the PU-GAN protocol (CD, HD, P2F ×10⁻³ at 4× and 16×), the model
    /// and the midpoint baseline side by side.
    EvalUpsample(eval_upsample::Args),
    /// Draw the cloud as a PNG, coloured by sharpness, patch, edge, normal, height or D2M.
    Render(render::Args),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    if let Some(t) = cli.threads {
        if t == 0 {
            return Err(CliError::Usage("--threads must be at least 1".into()));
        }
        // Fails only if a pool already exists, in which case that pool is used.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    let progress = if cli.quiet {
        crate::core::progress::Progress::hidden()
    } else {
        progress::terminal()
    };
    match cli.command {
        Command::Info(a) => info::run(a, &progress),
        Command::Convert(a) => convert::run(a, &progress),
        Command::Normals(a) => normals::run(a, &progress),
        Command::Sample(a) => sample::run_sample(a, &progress),
        Command::Synth(a) => sample::run_synth(a, &progress),
        Command::Project(a) => project::run(a, &progress),
        Command::Sharpness(a) => sharpness::run(a, &progress),
        Command::Smooth(a) => smooth::run(a, &progress),
        Command::Upsample(a) => upsample::run(a, &progress),
        Command::Segment(a) => segment::run(a, &progress),
        Command::Edges(a) => edges::run(a, &progress),
        Command::Dataset(a) => dataset::run(a, &progress),
        #[cfg(feature = "service")]
        Command::Serve(a) => serve::run(a),
        Command::Submit(a) => submit::run_command(a, cli.quiet),
        #[cfg(feature = "service")]
        Command::Openapi(a) => openapi::run(a),
        Command::Shapes(a) => shapes::run(a),
        Command::Probe(a) => probe::run(a),
        Command::Eval(a) => eval::run(a, &progress),
        Command::EvalSharpness(a) => eval_sharpness::run(a, &progress),
        Command::EvalUpsample(a) => eval_upsample::run(a, &progress),
        Command::Render(a) => render::run(a, &progress),
    }
}
