//! `crease sample` (points on a mesh) and `crease synth` (training shapes with exact ground truth).

use std::path::PathBuf;

use super::args::{check_counts, write_sampled};
use super::{CliError, SampleArgs};
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::spatial::{delta, KdTree};
use crate::data::synth;
use crate::io;

/// Arguments of `crease sample`.
#[derive(Debug, clap::Args)]
pub struct SampleCmd {
    /// Input mesh (.obj, .off, .stl, .ply with faces).
    mesh: PathBuf,
    /// Output cloud.
    #[arg(short, long)]
    output: PathBuf,
    /// Number of points.
    #[arg(long)]
    points: usize,
    #[command(flatten)]
    sample: SampleArgs,
    /// Add `sharpness_gt` from the mesh edges with a dihedral angle over 30°.
    #[arg(long)]
    sharpness_gt: bool,
    /// Add `sharpness_gt` from these exact feature curves instead (a PLY with `vertex` and
    /// `edge` elements, as training/cadgen writes them).
    #[arg(long, value_name = "CURVES.ply")]
    curves: Option<PathBuf>,
}

/// Samples the mesh, adds noise in δ of the clean samples, writes the cloud.
pub fn run_sample(a: SampleCmd, progress: &Progress) -> Result<(), CliError> {
    check_counts(a.points, a.sample.noise)?;
    progress.report("sampling", 0.0);
    let m = io::read_mesh(&a.mesh)?;
    let mut cloud = sampling::sample_mesh(&m, a.points, a.sample.seed, a.sample.method);
    let d = if let Some(path) = &a.curves {
        let features: Vec<synth::Feature> = io::read_curves(path)?
            .into_iter()
            .map(|[p, q]| synth::Feature::Segment(p, q))
            .collect();
        synth::attach_ground_truth(&mut cloud, &features, true)
    } else if a.sharpness_gt {
        let features = synth::mesh_features(&m, synth::DIHEDRAL_DEGREES);
        synth::attach_ground_truth(&mut cloud, &features, true)
    } else {
        delta(&cloud.positions, &KdTree::new(&cloud.positions))
    };
    progress.report("sampling", 0.7);
    write_sampled(cloud, d, &a.sample, &a.output)?;
    progress.report("sampling", 1.0);
    Ok(())
}

/// Arguments of `crease synth`.
#[derive(Debug, clap::Args)]
pub struct SynthCmd {
    /// Shape to generate.
    #[arg(value_enum)]
    shape: synth::Shape,
    /// Output cloud.
    #[arg(short, long)]
    output: PathBuf,
    /// Number of points.
    #[arg(long, default_value_t = 20_000)]
    points: usize,
    #[command(flatten)]
    sample: SampleArgs,
}

/// Samples the analytic shape with `sharpness_gt`, adds noise, writes the cloud.
pub fn run_synth(a: SynthCmd, progress: &Progress) -> Result<(), CliError> {
    check_counts(a.points, a.sample.noise)?;
    progress.report("sampling", 0.0);
    let (mut cloud, features) =
        synth::sample_shape_with(a.shape, a.points, a.sample.seed, a.sample.method);
    let d = synth::attach_ground_truth(&mut cloud, &features, false);
    progress.report("sampling", 0.7);
    write_sampled(cloud, d, &a.sample, &a.output)?;
    progress.report("sampling", 1.0);
    Ok(())
}
