//! `crease eval-upsample`: the PU-GAN protocol (2,048 Poisson-disk input points on each mesh
//! normalised to the unit sphere; CD, HD and P2F ×10⁻³ against Poisson-disk ground truth at
//! 4× and 16×), for the upsampler and the midpoint baseline B0 side by side in one run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::CliError;
use crate::core::mesh::MeshIndex;
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::spatial::{delta, KdTree};
use crate::data::upsample_eval::{self, PuScore};
use crate::features::infer::{self, Model};
use crate::features::upsample::{self, Mode, Params};
use crate::pipeline::PipelineError;

/// Name of the midpoint baseline among `--method`s.
const B0: &str = "b0";

/// Arguments of `crease eval-upsample`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of benchmark meshes (.off, .obj, .ply, .stl), all scored in name order.
    #[arg(long, value_name = "DIR")]
    meshes: Vec<PathBuf>,
    /// A mesh scored on its own. Repeatable.
    #[arg(long)]
    mesh: Vec<PathBuf>,
    /// Methods: a super-resolution model name, DIR/NAME for a model in another folder's
    /// manifest, or `b0` (midpoints to the k = max(8, 2 × factor) nearest, thinned by farthest
    /// points). Repeatable;
    /// default: the default model and b0.
    #[arg(long)]
    method: Vec<String>,
    /// Factors (the output holds N × the input's points), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "4,16")]
    factor: Vec<usize>,
    /// Input points per mesh (Poisson disk).
    #[arg(long, default_value_t = 2048)]
    points: usize,
    /// Heightmap radius pattern of the model (its radius is used).
    #[arg(long, value_enum, default_value_t = Mode::Smooth)]
    mode: Mode,
    /// Random seed of the samples.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write every score here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write each output cloud here (MESH.METHOD.xN.ply, unit-sphere coordinates).
    #[arg(long, value_name = "DIR")]
    dump: Option<PathBuf>,
}

/// One method on one mesh at one factor (×10⁻³).
#[derive(Debug, Clone, Serialize)]
struct Row {
    mesh: String,
    method: String,
    factor: usize,
    cd: f64,
    hd: f64,
    p2f: f64,
    points: usize,
    seconds: f64,
}

enum Method {
    B0,
    Model(std::sync::Arc<Model>),
}

fn load(spec: &str) -> Result<Method, CliError> {
    if spec == B0 {
        return Ok(Method::B0);
    }
    let m = match spec.rsplit_once('/') {
        Some((dir, name)) => {
            std::sync::Arc::new(Model::load(Path::new(dir), name).map_err(PipelineError::from)?)
        }
        None => infer::cached(spec).map_err(PipelineError::from)?,
    };
    Ok(Method::Model(m))
}

fn mesh_files(a: &Args) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for dir in &a.meshes {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| CliError::Usage(format!("--meshes {}: {e}", dir.display())))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| crate::io::is_mesh_file(p))
            .collect();
        found.sort();
        out.extend(found);
    }
    out.extend(a.mesh.iter().cloned());
    if out.is_empty() {
        return Err(CliError::Usage(
            "nothing to score: give --meshes DIR or --mesh FILE".into(),
        ));
    }
    Ok(out)
}

/// Upsamples and scores every mesh; prints the means, writes the JSON.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    if a.points < upsample::MIN_POINTS
        || a.factor.is_empty()
        || a.factor
            .iter()
            .any(|f| !(2..=upsample::MAX_FACTOR).contains(f))
    {
        return Err(CliError::Usage(format!(
            "--points {} --factor {:?}: use at least {} points and factors 2 to 256",
            a.points,
            a.factor,
            upsample::MIN_POINTS
        )));
    }
    let names = if a.method.is_empty() {
        vec![upsample::DEFAULT_MODEL.to_string(), B0.to_string()]
    } else {
        a.method.clone()
    };
    let methods = names
        .iter()
        .map(|s| load(s))
        .collect::<Result<Vec<_>, _>>()?;
    let files = mesh_files(&a)?;
    let mut rows: Vec<Row> = Vec::new();
    for (fi, path) in files.iter().enumerate() {
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let raw = crate::io::read_mesh(path)?;
        let mesh = upsample_eval::unit_mesh(&raw);
        let index = MeshIndex::new(mesh.clone()).map_err(|source| CliError::Mesh {
            path: path.clone(),
            source,
        })?;
        let input = sampling::sample_poisson(&mesh, a.points, a.seed ^ 0x1a2b).positions;
        let tree = KdTree::new(&input);
        let nrm = normals::compute(&input, &tree, normals::DEFAULT_K, &Progress::hidden());
        let d = delta(&input, &tree);
        for &factor in &a.factor {
            let truth =
                sampling::sample_poisson(&mesh, factor * a.points, a.seed ^ 0x3c4d ^ factor as u64)
                    .positions;
            for (mname, m) in names.iter().zip(&methods) {
                let t0 = Instant::now();
                let pred = match m {
                    Method::B0 => upsample_eval::midpoints(&input, factor, (2 * factor).max(8)),
                    Method::Model(model) => {
                        let p = Params {
                            mode: a.mode,
                            factor: Some(factor),
                        };
                        let up = upsample::upsample(
                            &input,
                            &nrm,
                            &tree,
                            d,
                            &p,
                            model,
                            &Progress::hidden(),
                        )
                        .map_err(PipelineError::from)?;
                        let mut all = input.clone();
                        all.extend(up.positions);
                        all
                    }
                };
                let seconds = t0.elapsed().as_secs_f64();
                if let Some(dir) = &a.dump {
                    let tag = mname.rsplit('/').next().unwrap_or(mname);
                    let out = dir.join(format!("{name}.{tag}.x{factor}.ply"));
                    let cloud = crate::core::cloud::PointCloud::from_positions(pred.clone());
                    super::args::write_plain(&out, &cloud, false)?;
                }
                let PuScore { cd, hd, p2f } = upsample_eval::score(&pred, &truth, &index);
                rows.push(Row {
                    mesh: name.clone(),
                    method: mname.clone(),
                    factor,
                    cd: cd * 1e3,
                    hd: hd * 1e3,
                    p2f: p2f * 1e3,
                    points: pred.len(),
                    seconds,
                });
            }
        }
        progress.report("eval-upsample", (fi + 1) as f32 / files.len() as f32);
    }
    println!("| factor | method | CD ×10⁻³ | HD ×10⁻³ | P2F ×10⁻³ | s per mesh | meshes |");
    println!("|---|---|---|---|---|---|---|");
    for &factor in &a.factor {
        for mname in &names {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.factor == factor && &r.method == mname)
                .collect();
            let n = sel.len().max(1) as f64;
            let mean = |f: &dyn Fn(&Row) -> f64| sel.iter().map(|r| f(r)).sum::<f64>() / n;
            println!(
                "| {factor}× | {mname} | {:.3} | {:.3} | {:.3} | {:.2} | {} |",
                mean(&|r| r.cd),
                mean(&|r| r.hd),
                mean(&|r| r.p2f),
                mean(&|r| r.seconds),
                sel.len()
            );
        }
    }
    if let Some(path) = &a.json {
        let report = serde_json::json!({
            "settings": {"points": a.points, "factors": a.factor, "mode": a.mode, "seed": a.seed,
                          "methods": names},
            "rows": rows,
        });
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        crate::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
