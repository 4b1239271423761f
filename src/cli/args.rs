//! Options shared by several commands, and the steps they share: read, run stages, write.

use std::path::{Path, PathBuf};

use clap::Args;

use super::CliError;
use crate::core::cloud::{NonFinitePolicy, PointCloud};
use crate::core::progress::Progress;
use crate::core::sampling::{self, SampleMethod};
use crate::io::{self, BinLayout, ReadOptions, WriteOptions};
use crate::pipeline::{self, PipelineError, Run, Stage};

/// Options for reading input clouds.
#[derive(Debug, Args, Clone)]
pub struct InputArgs {
    /// Record layout of .bin input.
    #[arg(long, value_enum, default_value_t = BinLayout::Xyz)]
    pub layout: BinLayout,
    /// Drop points with NaN/inf coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
}

impl InputArgs {
    /// The reader settings these flags ask for.
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions {
            layout: self.layout,
            non_finite: if self.drop_non_finite {
                NonFinitePolicy::Drop
            } else {
                NonFinitePolicy::Error
            },
        }
    }

    /// Reads the cloud at `path`.
    pub fn read(&self, path: &Path) -> Result<PointCloud, CliError> {
        Ok(io::read_cloud(path, &self.read_options())?)
    }
}

/// Input, output and format flags of the commands that run one stage on a cloud.
#[derive(Debug, Args, Clone)]
pub struct StageIo {
    /// Input cloud (.ply, .bin, .xyz).
    pub input: PathBuf,
    /// Output file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write ASCII PLY.
    #[arg(long)]
    pub ascii: bool,
    #[command(flatten)]
    pub read: InputArgs,
}

impl StageIo {
    /// Checks `stage`, reads the input and runs the stage (with its prerequisites) on it.
    pub fn run(&self, stage: Stage, progress: &Progress) -> Result<Run, CliError> {
        stage.validate().map_err(flag_error)?;
        let cloud = self.read.read(&self.input)?;
        let r = pipeline::run(cloud, &[stage], progress)?;
        report_unmoved(&r);
        Ok(r)
    }

    /// Runs `stage` on the input and writes the cloud (binary PLY unless `--ascii`).
    pub fn apply(&self, stage: Stage, progress: &Progress) -> Result<(), CliError> {
        let r = self.run(stage, progress)?;
        write_plain(&self.output, &r.cloud, self.ascii)
    }
}

/// Says on stderr how many points smoothing had to leave where they were.
pub fn report_unmoved(r: &Run) {
    if r.ran.unmoved > 0 {
        eprintln!(
            "note: {} points were left unmoved: within the smoothing radius they have only \
             duplicates of one position or points on one line; remove the duplicates or raise \
             --radius",
            r.ran.unmoved
        );
    }
}

/// A stage parameter out of range, worded with its command-line flag.
pub fn flag_error(e: PipelineError) -> CliError {
    match e {
        PipelineError::BadParameter {
            param,
            value,
            range,
            ..
        } => CliError::Usage(format!(
            "--{} {value}: use {range}",
            param.replace('_', "-")
        )),
        e => CliError::Stage(e),
    }
}

/// Options shared by the commands that sample surfaces.
#[derive(Debug, Args, Clone)]
pub struct SampleArgs {
    /// Gaussian noise along the normals, sigma in δ of the clean samples.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f32,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampling method.
    #[arg(long, value_enum, default_value_t = SampleMethod::Uniform)]
    pub method: SampleMethod,
    /// Write ASCII PLY.
    #[arg(long)]
    pub ascii: bool,
}

/// Adds noise of `a.noise`·`delta` along the normals, then writes `cloud` to `output`.
pub fn write_sampled(
    mut cloud: PointCloud,
    delta: f32,
    a: &SampleArgs,
    output: &Path,
) -> Result<(), CliError> {
    if a.noise > 0.0 {
        sampling::add_normal_noise(&mut cloud, a.noise * delta, a.seed);
    }
    write_plain(output, &cloud, a.ascii)
}

/// Writes `cloud` to `output` (binary PLY unless `ascii`).
pub fn write_plain(output: &Path, cloud: &PointCloud, ascii: bool) -> Result<(), CliError> {
    io::write_cloud(
        output,
        cloud,
        &WriteOptions {
            ascii,
            ..Default::default()
        },
    )?;
    Ok(())
}

/// Checks a point count and a noise level given in δ.
pub fn check_counts(points: usize, noise: f32) -> Result<(), CliError> {
    if points == 0 || points > 100_000_000 {
        return Err(CliError::Usage(format!(
            "--points {points}: use 1 to 100000000"
        )));
    }
    if !(0.0..=100.0).contains(&noise) {
        return Err(CliError::Usage(format!(
            "--noise {noise}: use 0 to 100 (in δ)"
        )));
    }
    Ok(())
}
