//! `crease eval`: D2M, Hausdorff and Chamfer distance against a reference mesh (§6.2).

use std::path::{Path, PathBuf};

use glam::Vec3;

use super::{CliError, InputArgs};
use crate::core::cloud::PointCloud;
use crate::core::mesh::MeshIndex;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::spatial::{delta, KdTree};
use crate::data::curves::CurveIndex;
use crate::data::dataset::part_features;
use crate::data::{eval, smooth_score, synth};
use crate::io;

/// Arguments of `crease eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Points (cloud) or mesh to evaluate.
    points: PathBuf,
    /// Reference mesh.
    #[arg(long)]
    reference: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// The clean samples the evaluated points were made from, in the same order: also split
    /// D2M by each clean sample's distance to the nearest sharp curve, in δ of the clean
    /// samples, and score the extra points after them as placed edge points.
    #[arg(long, value_name = "CLOUD")]
    clean: Option<PathBuf>,
    /// The reference's exact sharp curves for `--clean` (default: `NAME.curves.ply` beside
    /// the reference as training/cadgen writes it, else its edges with dihedral angles over 30°).
    #[arg(long, value_name = "CURVES.ply", requires = "clean")]
    curves: Option<PathBuf>,
    /// Seed for subsampling and surface samples.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    read: InputArgs,
}

/// Prints the metrics of the points (or of a mesh's vertices and samples).
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    progress.report("evaluating", 0.0);
    let m = io::read_mesh(&a.reference)?;
    let idx = MeshIndex::new(m).map_err(|source| CliError::Mesh {
        path: a.reference.clone(),
        source,
    })?;
    let (report, points) = if io::is_mesh_file(&a.points) {
        let pm = io::read_mesh(&a.points)?;
        let n = idx.mesh().vertices.len();
        let samples = sampling::sample_uniform(&pm, n, a.seed ^ 0x5a).positions;
        let r = eval::evaluate_samples(&pm.vertices, &samples, &idx, a.seed);
        (r, pm.vertices)
    } else {
        let world = world_points(&a.read.read(&a.points)?);
        (eval::evaluate(&world, &idx, a.seed), world)
    };
    let features = match &a.clean {
        Some(clean) => Some(score_features(&a, &points, clean, &idx)?),
        None => None,
    };
    progress.report("evaluating", 1.0);
    if a.json {
        let mut v = serde_json::to_value(&report).unwrap_or_default();
        if let (Some(f), Some(obj)) = (&features, v.as_object_mut()) {
            obj.insert(
                "features".into(),
                serde_json::to_value(f).unwrap_or_default(),
            );
        }
        println!("{v}");
    } else {
        let d = report.d2m;
        println!(
            "D2M  min {:.6e}  max {:.6e}  mean {:.6e}  std {:.6e}",
            d.min, d.max, d.mean, d.std
        );
        println!("HD   {:.6e}", report.hd);
        println!("CD   {:.6e}", report.cd);
        println!("N    {}", report.n_samples);
        if let Some(f) = features {
            println!(
                "by distance of the clean sample to a sharp curve (D2M in δ = {:.6e}):",
                f.delta_clean
            );
            for b in &f.bins {
                let to = b.to.map_or("∞".to_string(), |t| format!("{t}δ"));
                println!(
                    "  {}δ–{to}: {} points, mean {:.4}, max {:.4}",
                    b.from, b.count, b.d2m_mean, b.d2m_max
                );
            }
            let e = &f.edge_points;
            println!(
                "edge points: {}, distance to the curves mean {:.4}δ max {:.4}δ, {:.1}% of the curve length within 1δ",
                e.count,
                e.distance_mean,
                e.distance_max,
                100.0 * e.coverage
            );
        }
    }
    Ok(())
}

/// The cloud's points in world coordinates, as the mesh has them (georeferenced clouds too).
fn world_points(c: &PointCloud) -> Vec<Vec3> {
    (0..c.len()).map(|i| c.world(i).as_vec3()).collect()
}

/// The split D2M and edge-point scores of the evaluated points `out` against exact curves.
fn score_features(
    a: &Args,
    out: &[Vec3],
    clean: &Path,
    idx: &MeshIndex,
) -> Result<smooth_score::SmoothScore, CliError> {
    let curves = match &a.curves {
        Some(path) => CurveIndex::new(
            io::read_curves(path)?
                .into_iter()
                .map(|[p, q]| (p, q))
                .collect(),
        ),
        None => CurveIndex::new(synth::segments(&part_features(idx.mesh(), &a.reference)?)),
    };
    let clean_pts = world_points(&a.read.read(clean)?);
    let d = delta(&clean_pts, &KdTree::new(&clean_pts));
    smooth_score::score(&clean_pts, out, idx, &curves, d).ok_or_else(|| {
        CliError::Usage(format!(
            "{} holds {} points, fewer than the {} clean samples in {}: pass the cloud the \
             evaluated points were made from",
            a.points.display(),
            out.len(),
            clean_pts.len(),
            clean.display()
        ))
    })
}
