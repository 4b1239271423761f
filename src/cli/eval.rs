//! `crease eval`: D2M, Hausdorff and Chamfer distance against a reference mesh (§6.2).

use std::path::PathBuf;

use super::{CliError, InputArgs};
use crate::core::mesh::MeshIndex;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::data::eval;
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
    let report = if io::is_mesh_file(&a.points) {
        let pm = io::read_mesh(&a.points)?;
        let n = idx.mesh().vertices.len();
        let samples = sampling::sample_uniform(&pm, n, a.seed ^ 0x5a).positions;
        eval::evaluate_samples(&pm.vertices, &samples, &idx, a.seed)
    } else {
        let c = a.read.read(&a.points)?;
        // The mesh is in world coordinates; so are georeferenced clouds' points here.
        let world: Vec<_> = (0..c.len()).map(|i| c.world(i).as_vec3()).collect();
        eval::evaluate(&world, &idx, a.seed)
    };
    progress.report("evaluating", 1.0);
    if a.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        let d = report.d2m;
        println!(
            "D2M  min {:.6e}  max {:.6e}  mean {:.6e}  std {:.6e}",
            d.min, d.max, d.mean, d.std
        );
        println!("HD   {:.6e}", report.hd);
        println!("CD   {:.6e}", report.cd);
        println!("N    {}", report.n_samples);
    }
    Ok(())
}
