//! `crease eval-upsample`: the PU-GAN protocol (2,048 Poisson-disk input points on each mesh
//! normalised to the unit sphere; CD, HD and P2F ×10⁻³ against Poisson-disk ground truth at
//! 4× and 16×), for the upsampler and the midpoint baseline B0 side by side in one run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::CliError;
use crate::core::cloud::PointCloud;
use crate::core::mesh::MeshIndex;
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::spatial::{delta, KdTree};
use crate::data::dataset::read_part;
use crate::data::field_score::Score;
use crate::data::synth;
use crate::data::upsample_eval::{self, PuScore};
use crate::features::infer::{self, Model};
use crate::features::sharpness;
use crate::features::upsample::{self, Mode, Params};
use crate::pipeline::{PipelineError, Stage};

/// Name of the midpoint baseline among `--method`s.
const B0: &str = "b0";
/// Name of the jet baseline among `--method`s: B0's points projected onto local quadrics.
const B1: &str = "b1";
/// Neighbours of B1's quadric fits.
const B1_K: usize = 16;
/// Name of the sampling floor among `--method`s: a fresh Poisson-disk sample of the surface.
const FLOOR: &str = "floor";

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
    /// manifest, `b0` (midpoints to the k = max(8, 2 × factor) nearest, thinned by farthest
    /// points), `b1` (those projected onto a quadric fitted to their 16 nearest input points)
    /// or `floor` (a fresh Poisson-disk sample of the true surface: what sampling alone
    /// scores). Repeatable;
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
    /// Score sharpness-field super-resolution with this sharpness model instead (§5.3): the
    /// input's field carried to the new points and refined (`upsample --sharpness`) against
    /// the field recomputed on the upsampled cloud, both against the truth from the curves
    /// beside each mesh (NAME.curves.ply, else dihedral angles over 30°), in the new δ.
    #[arg(long, value_name = "MODEL")]
    sharpness_sr: Option<String>,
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
    /// CD's prediction→truth and truth→prediction halves.
    cd_to_truth: f64,
    cd_from_truth: f64,
    /// CD with the prediction normalised by the truth's centre and scale.
    cd_shared: f64,
    points: usize,
    seconds: f64,
}

enum Method {
    B0,
    B1,
    Floor,
    Model(std::sync::Arc<Model>),
}

fn load(spec: &str) -> Result<Method, CliError> {
    match spec {
        B0 => return Ok(Method::B0),
        B1 => return Ok(Method::B1),
        FLOOR => return Ok(Method::Floor),
        _ => {}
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
    if let Some(model) = &a.sharpness_sr {
        return sharpness_sr(&a, model, progress);
    }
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
                    Method::B1 => upsample_eval::jet_project(
                        &upsample_eval::midpoints(&input, factor, (2 * factor).max(8)),
                        input.len(),
                        B1_K,
                    ),
                    Method::Floor => {
                        let seed = a.seed ^ 0x5e6f ^ factor as u64;
                        sampling::sample_poisson(&mesh, factor * a.points, seed).positions
                    }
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
                    let cloud = PointCloud::from_positions(pred.clone());
                    super::args::write_plain(&out, &cloud, false)?;
                }
                let sc: PuScore = upsample_eval::score(&pred, &truth, &index);
                rows.push(Row {
                    mesh: name.clone(),
                    method: mname.clone(),
                    factor,
                    cd: sc.cd * 1e3,
                    hd: sc.hd * 1e3,
                    p2f: sc.p2f * 1e3,
                    cd_to_truth: sc.cd_to_truth * 1e3,
                    cd_from_truth: sc.cd_from_truth * 1e3,
                    cd_shared: sc.cd_shared * 1e3,
                    points: pred.len(),
                    seconds,
                });
            }
        }
        progress.report("eval-upsample", (fi + 1) as f32 / files.len() as f32);
    }
    println!(
        "| factor | method | CD ×10⁻³ | HD ×10⁻³ | P2F ×10⁻³ | CD in truth's frame | s per mesh | meshes |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for &factor in &a.factor {
        for mname in &names {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.factor == factor && &r.method == mname)
                .collect();
            let n = sel.len().max(1) as f64;
            let mean = |f: &dyn Fn(&Row) -> f64| sel.iter().map(|r| f(r)).sum::<f64>() / n;
            println!(
                "| {factor}× | {mname} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {} |",
                mean(&|r| r.cd),
                mean(&|r| r.hd),
                mean(&|r| r.p2f),
                mean(&|r| r.cd_shared),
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

/// One path to the upsampled cloud's field on one mesh at one factor.
#[derive(Debug, Clone, Serialize)]
struct SrRow {
    mesh: String,
    method: String,
    factor: usize,
    /// `refined` (the input's field carried to the new points and refined near edges, as
    /// `upsample --sharpness` does) or `recomputed`.
    path: &'static str,
    score: Score,
    /// Seconds of the whole path (upsampling included) and of its field alone.
    seconds: f64,
    field_seconds: f64,
}

/// Times one pipeline run of `stages` on `cloud`.
fn timed(cloud: PointCloud, stages: &[Stage]) -> Result<(crate::pipeline::Run, f64), CliError> {
    let t = Instant::now();
    let r = crate::pipeline::run(cloud, stages, &Progress::hidden())?;
    Ok((r, t.elapsed().as_secs_f64()))
}

/// Sharpness-field super-resolution: refined (sharpness on the input, then `upsample
/// --sharpness`) against recomputed (upsample, then sharpness on the dense cloud).
fn sharpness_sr(a: &Args, sharpness_model: &str, progress: &Progress) -> Result<(), CliError> {
    let names: Vec<String> = if a.method.is_empty() {
        vec![upsample::DEFAULT_MODEL.to_string()]
    } else {
        a.method.clone()
    };
    if names.iter().any(|n| [B0, B1, FLOOR].contains(&n.as_str())) {
        return Err(CliError::Usage(
            "--sharpness-sr scores super-resolution models only; drop b0, b1 and floor".into(),
        ));
    }
    let files = mesh_files(a)?;
    let mut rows = Vec::new();
    for (fi, path) in files.iter().enumerate() {
        let (mesh, features, name) = read_part(path)?;
        let pos = sampling::sample_poisson(&mesh, a.points, a.seed ^ 0x1a2b).positions;
        let tree = KdTree::new(&pos);
        let nrm = normals::compute(&pos, &tree, normals::DEFAULT_K, &Progress::hidden());
        let mut cloud = PointCloud::from_positions(pos);
        cloud.normals = Some(nrm);
        for &factor in &a.factor {
            for model in &names {
                let up = |sharpness| Stage::Upsample {
                    mode: a.mode,
                    factor: Some(factor),
                    sharpness,
                    model: model.clone(),
                    sharpness_model: sharpness_model.to_string(),
                };
                let field = Stage::Sharpness {
                    model: sharpness_model.to_string(),
                    radius: sharpness::DEFAULT_RADIUS,
                    refine: false,
                };
                let (c1, t_field) = timed(cloud.clone(), std::slice::from_ref(&field))?;
                let (carried, t_carry) = timed(c1.cloud, &[up(true)])?;
                let (dense, t_up) = timed(cloud.clone(), &[up(false)])?;
                let (recomputed, t_re) = timed(dense.cloud, &[field])?;
                let mut truth_cloud = PointCloud::from_positions(carried.cloud.positions.clone());
                synth::attach_ground_truth(&mut truth_cloud, &features, true);
                let truth = truth_cloud
                    .attribute_f32("sharpness_gt")
                    .map(<[f32]>::to_vec)
                    .unwrap_or_default();
                let field_of = |r: &crate::pipeline::Run| {
                    r.cloud
                        .attribute_f32("sharpness")
                        .map(<[f32]>::to_vec)
                        .unwrap_or_default()
                };
                // The carried field's extra seconds over a plain upsampling are its share.
                let carry_field = t_field + (t_carry - t_up).max(0.0);
                for (path, r, seconds, field_seconds) in [
                    ("refined", &carried, t_field + t_carry, carry_field),
                    ("recomputed", &recomputed, t_up + t_re, t_re),
                ] {
                    rows.push(SrRow {
                        mesh: name.clone(),
                        method: model.clone(),
                        factor,
                        path,
                        score: Score::of(&field_of(r), &truth),
                        seconds,
                        field_seconds,
                    });
                }
            }
        }
        progress.report("eval-upsample", (fi + 1) as f32 / files.len() as f32);
    }
    println!("| factor | method | field | SSE ratio | recall | FPR | s | field s | meshes |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for &factor in &a.factor {
        for m in &names {
            for path in ["refined", "recomputed"] {
                let sel: Vec<&SrRow> = rows
                    .iter()
                    .filter(|r| r.factor == factor && &r.method == m && r.path == path)
                    .collect();
                let n = sel.len().max(1) as f64;
                let mean = |f: &dyn Fn(&SrRow) -> f64| sel.iter().map(|r| f(r)).sum::<f64>() / n;
                println!(
                    "| {factor}× | {m} | {path} | {:.3} | {:.3} | {:.4} | {:.2} | {:.2} | {} |",
                    mean(&|r| r.score.sse_ratio),
                    mean(&|r| r.score.recall),
                    mean(&|r| r.score.fpr),
                    mean(&|r| r.seconds),
                    mean(&|r| r.field_seconds),
                    sel.len()
                );
            }
        }
    }
    if let Some(path) = &a.json {
        let report = serde_json::json!({
            "settings": {"points": a.points, "factors": a.factor, "mode": a.mode, "seed": a.seed,
                          "methods": names, "sharpness_model": sharpness_model},
            "rows": rows,
        });
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        crate::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
