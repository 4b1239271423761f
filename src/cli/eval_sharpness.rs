//! `crease eval-sharpness`: sharpness fields scored against exact feature curves (DEF-style
//! detection at s ≥ 0.75, RMSE of min(d, 4δ), SSE ratio), per shape and averaged over shapes,
//! per noise level, for several models and the PCA baseline side by side in one run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;
use serde::Serialize;

use super::CliError;
use crate::core::cloud::AttrData;
use crate::core::mesh::MeshIndex;
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::scan;
use crate::core::spatial::{delta, KdTree};
use crate::data::dataset::{curves_beside, read_part};
use crate::data::field_score::{self, Score};
use crate::data::synth::{self, Shape};
use crate::features::infer::{self, Model};
use crate::features::{crease_distance, sharpness, variation};
use crate::local::representation::Cloud;
use crate::pipeline::PipelineError;

/// Name of the PCA surface-variation baseline among `--model`s.
const PCA: &str = "pca";

/// Arguments of `crease eval-sharpness`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of generated parts (`NAME.obj` + `NAME.curves.ply`, a training/cadgen split); the
    /// first `--limit` in name order are scored. Repeatable.
    #[arg(long, value_name = "DIR")]
    parts: Vec<PathBuf>,
    /// A mesh scored on its own (ground truth from `NAME.curves.ply` beside it, else from
    /// dihedral angles over 30°). Repeatable.
    #[arg(long)]
    mesh: Vec<PathBuf>,
    /// Also the half-pipe over neighbourhood radii 2δ–17δ (clean, 20,000 points).
    #[arg(long)]
    half_pipe: bool,
    /// Fields to score: a model name from the manifest, DIR/NAME for a model in another
    /// folder's manifest, either with `+refine` for its field refined near creases (as
    /// `sharpness --refine` does), or `pca`. Repeatable; default: every shipped model and `pca`.
    #[arg(long)]
    model: Vec<String>,
    /// Noise levels, σ in δ of the clean samples, along the true normals.
    #[arg(long, value_delimiter = ',', default_value = "0,1.5")]
    noise: Vec<f32>,
    /// Samples per shape (area-uniform, or hits of a virtual scan with `--scan-views`).
    #[arg(long, default_value_t = 30_000)]
    points: usize,
    /// Sample each part and mesh by a virtual scan from this many viewpoints (first hits of
    /// rays, noise along the rays) instead of area-uniformly; 0 = area-uniform.
    #[arg(long, default_value_t = 0)]
    scan_views: usize,
    /// Parts per `--parts` folder.
    #[arg(long, default_value_t = 40)]
    limit: usize,
    /// Neighbourhood radius, in δ of the (noisy) input.
    #[arg(long, default_value_t = sharpness::DEFAULT_RADIUS)]
    radius: f32,
    /// Seed of the samples and the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the whole report (every shape) as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also write each scored cloud here (`NAME.nNOISE.ply`: PCA normals, `sharpness_gt`,
    /// `concave`, and one column per field), for per-point analysis.
    #[arg(long, value_name = "DIR")]
    dump: Option<PathBuf>,
}

/// One field on one cloud.
#[derive(Debug, Serialize)]
struct FieldResult {
    #[serde(flatten)]
    score: Score,
    /// Seconds to compute the field (normals and tree excluded).
    seconds: f64,
}

/// One cloud: a shape at a noise level.
#[derive(Debug, Serialize)]
struct CaseResult {
    group: String,
    source: String,
    noise: f32,
    delta_clean: f32,
    fields: BTreeMap<String, FieldResult>,
}

#[derive(Debug, Serialize)]
struct HalfPipe {
    /// (radius in δ, SSE ratio).
    ratios: Vec<(u32, f64)>,
    /// Mean over 2δ–17δ.
    mean: f64,
    /// Worst ratio over 3δ–17δ.
    max_3_17: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    settings: serde_json::Value,
    /// Group → noise → field → mean score over shapes.
    summary: BTreeMap<String, BTreeMap<String, BTreeMap<String, Score>>>,
    half_pipe: BTreeMap<String, HalfPipe>,
    cases: Vec<CaseResult>,
}

/// Suffix of a `--model` that refines the model's field near creases (`crease_distance`).
const REFINE: &str = "+refine";

enum Field {
    Pca,
    /// A model, and whether its field is refined near creases.
    Model(std::sync::Arc<Model>, bool),
}

fn load_field(spec: &str) -> Result<(String, Field), CliError> {
    if spec == PCA {
        return Ok((PCA.into(), Field::Pca));
    }
    let (name, refine) = match spec.strip_suffix(REFINE) {
        Some(name) => (name, true),
        None => (spec, false),
    };
    let model = match name.rsplit_once('/') {
        Some((dir, name)) => {
            std::sync::Arc::new(Model::load(Path::new(dir), name).map_err(PipelineError::from)?)
        }
        None => infer::cached(name).map_err(PipelineError::from)?,
    };
    Ok((spec.to_string(), Field::Model(model, refine)))
}

/// A cloud ready for the fields: noisy positions, PCA normals, tree, δ, and the truth.
struct Prepared {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    tree: KdTree,
    delta: f32,
    truth: Vec<f32>,
    /// Points in valleys of the clean surface (scored apart: concave edges).
    concave: Vec<bool>,
}

/// Neighbourhood radius of the valley test, in δ of the clean samples.
const CONCAVE_RADIUS: f32 = 3.0;

fn prepare(
    mut cloud: crate::core::cloud::PointCloud,
    rays: Option<&[Vec3]>,
    features: &[synth::Feature],
    segments: bool,
    noise: f32,
    seed: u64,
) -> (Prepared, f32) {
    let d_clean = synth::attach_ground_truth(&mut cloud, features, segments);
    let truth = cloud
        .attribute_f32("sharpness_gt")
        .map(<[f32]>::to_vec)
        .unwrap_or_default();
    let concave = match &cloud.normals {
        Some(n) => field_score::concave(
            &cloud.positions,
            n,
            &KdTree::new(&cloud.positions),
            CONCAVE_RADIUS * d_clean,
        ),
        None => Vec::new(),
    };
    match rays {
        Some(r) => scan::add_ray_noise(&mut cloud, r, noise * d_clean, seed),
        None => sampling::add_normal_noise(&mut cloud, noise * d_clean, seed),
    }
    let tree = KdTree::new(&cloud.positions);
    let nrm = normals::compute(
        &cloud.positions,
        &tree,
        normals::DEFAULT_K,
        &Progress::hidden(),
    );
    let d = delta(&cloud.positions, &tree);
    (
        Prepared {
            positions: cloud.positions,
            normals: nrm,
            tree,
            delta: d,
            truth,
            concave,
        },
        d_clean,
    )
}

fn run_field(f: &Field, p: &Prepared, radius: f32) -> Result<Vec<f32>, CliError> {
    Ok(match f {
        Field::Pca => variation::compute(&p.positions, &p.tree, radius * p.delta),
        Field::Model(m, refine) => {
            let c = Cloud {
                positions: &p.positions,
                normals: &p.normals,
                tree: &p.tree,
                delta: p.delta,
            };
            let hidden = Progress::hidden();
            let s = sharpness::compute(&c, m, radius, &hidden).map_err(PipelineError::from)?;
            if *refine {
                crease_distance::refine(&c, &s, crease_distance::DEFAULT_GATE, &hidden)
            } else {
                s
            }
        }
    })
}

fn seed_of(name: &str, seed: u64) -> u64 {
    name.bytes().fold(seed ^ 0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Scores every field on every shape and noise level; prints the summary, writes the JSON.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    if a.parts.is_empty() && a.mesh.is_empty() && !a.half_pipe {
        return Err(CliError::Usage(
            "nothing to score: give --parts DIR, --mesh FILE or --half-pipe".into(),
        ));
    }
    if !(a.radius > 0.0 && a.radius <= 50.0) || a.points < 100 || a.scan_views > 64 {
        return Err(CliError::Usage(format!(
            "--radius {} --points {} --scan-views {}: use 0 < radius <= 50 (δ), at least 100 \
             points and at most 64 views",
            a.radius, a.points, a.scan_views
        )));
    }
    let specs = if a.model.is_empty() {
        let mut v: Vec<String> = infer::list().into_iter().map(|m| m.name).collect();
        v.push(PCA.into());
        v
    } else {
        a.model.clone()
    };
    let fields = specs
        .iter()
        .map(|s| load_field(s))
        .collect::<Result<Vec<_>, _>>()?;
    let mut shapes: Vec<(String, PathBuf)> = Vec::new();
    for dir in &a.parts {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| CliError::Usage(format!("--parts {}: {e}", dir.display())))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "obj") && curves_beside(p).is_some())
            .collect();
        if found.is_empty() {
            return Err(CliError::Usage(format!(
                "--parts {} holds no NAME.obj with NAME.curves.ply beside it; \
                 write a split with training/cadgen/generate.py",
                dir.display()
            )));
        }
        found.sort();
        shapes.extend(found.into_iter().take(a.limit).map(|p| ("parts".into(), p)));
    }
    shapes.extend(a.mesh.iter().map(|p| ("meshes".into(), p.clone())));

    let total = (shapes.len() * a.noise.len()).max(1);
    let mut cases = Vec::new();
    for (group, path) in &shapes {
        let (mesh, features, name) = read_part(path)?;
        let seed = seed_of(&name, a.seed);
        let (clean, rays) = if a.scan_views > 0 {
            let index = MeshIndex::new(mesh).map_err(|e| {
                CliError::Usage(format!(
                    "{}: {e}; a virtual scan needs triangles",
                    path.display()
                ))
            })?;
            let s = scan::virtual_scan(&index, a.points, a.scan_views, seed);
            (s.cloud, Some(s.rays))
        } else {
            (sampling::sample_uniform(&mesh, a.points, seed), None)
        };
        for &noise in &a.noise {
            let (p, d_clean) = prepare(
                clean.clone(),
                rays.as_deref(),
                &features,
                true,
                noise,
                seed ^ 0x77,
            );
            let mut results = BTreeMap::new();
            let mut dumped = a.dump.as_ref().map(|_| {
                let mut c = crate::core::cloud::PointCloud::from_positions(p.positions.clone());
                c.normals = Some(p.normals.clone());
                let concave = p.concave.iter().map(|&b| b as u32).collect();
                // Lengths match the cloud's, so these cannot fail.
                let _ = c.set_attribute("sharpness_gt", AttrData::F32(p.truth.clone()));
                let _ = c.set_attribute("concave", AttrData::U32(concave));
                c
            });
            for (fname, f) in &fields {
                let t = Instant::now();
                let s = run_field(f, &p, a.radius)?;
                if let Some(c) = dumped.as_mut() {
                    let column: String = fname
                        .rsplit('/')
                        .next()
                        .unwrap_or(fname)
                        .chars()
                        .map(|ch| if ch.is_ascii_alphanumeric() { ch } else { '_' })
                        .collect();
                    let _ = c.set_attribute(&format!("s_{column}"), AttrData::F32(s.clone()));
                }
                results.insert(
                    fname.clone(),
                    FieldResult {
                        score: Score::split(&s, &p.truth, &p.concave),
                        seconds: t.elapsed().as_secs_f64(),
                    },
                );
            }
            if let (Some(dir), Some(c)) = (&a.dump, &dumped) {
                std::fs::create_dir_all(dir)
                    .map_err(|e| CliError::Usage(format!("--dump {}: {e}", dir.display())))?;
                let stem = Path::new(&name)
                    .file_stem()
                    .map_or(name.clone(), |s| s.to_string_lossy().into_owned());
                super::args::write_plain(&dir.join(format!("{stem}.n{noise}.ply")), c, false)?;
            }
            cases.push(CaseResult {
                group: group.clone(),
                source: name.clone(),
                noise,
                delta_clean: d_clean,
                fields: results,
            });
            progress.report("eval-sharpness", cases.len() as f32 / total as f32);
        }
    }

    let mut half_pipe = BTreeMap::new();
    if a.half_pipe {
        let (cloud, features) = synth::sample_shape(Shape::HalfPipe, 20_000, 1 ^ a.seed);
        // Analytic features, not segments.
        let (p, _) = prepare(cloud, None, &features, false, 0.0, 1);
        let zero: f64 = p.truth.iter().map(|t| (*t as f64).powi(2)).sum();
        for (fname, f) in &fields {
            let mut ratios = Vec::new();
            for r in 2..=17u32 {
                let s = run_field(f, &p, r as f32)?;
                let sse: f64 = s
                    .iter()
                    .zip(&p.truth)
                    .map(|(a, b)| ((a - b) as f64).powi(2))
                    .sum();
                ratios.push((r, sse / zero.max(1e-30)));
            }
            let mean = ratios.iter().map(|r| r.1).sum::<f64>() / ratios.len() as f64;
            let max_3_17 = ratios
                .iter()
                .filter(|r| r.0 >= 3)
                .map(|r| r.1)
                .fold(0.0, f64::max);
            half_pipe.insert(
                fname.clone(),
                HalfPipe {
                    ratios,
                    mean,
                    max_3_17,
                },
            );
        }
    }

    let mut summary: BTreeMap<String, BTreeMap<String, BTreeMap<String, Score>>> = BTreeMap::new();
    for group in ["parts", "meshes"] {
        for &noise in &a.noise {
            let of: Vec<&CaseResult> = cases
                .iter()
                .filter(|c| c.group == group && c.noise == noise)
                .collect();
            if of.is_empty() {
                continue;
            }
            for (fname, _) in &fields {
                let scores: Vec<Score> = of.iter().map(|c| c.fields[fname].score).collect();
                summary
                    .entry(group.into())
                    .or_default()
                    .entry(format!("{noise}"))
                    .or_default()
                    .insert(fname.clone(), Score::mean(&scores));
            }
        }
    }
    print_summary(&summary, &half_pipe, &cases);
    if let Some(path) = &a.json {
        let report = Report {
            settings: serde_json::json!({
                "points": a.points, "scan_views": a.scan_views, "radius": a.radius, "noise": a.noise, "seed": a.seed,
                "limit": a.limit, "parts": a.parts, "meshes": a.mesh, "fields": specs,
                "sampling": if a.scan_views > 0 {
                    "virtual scan; noise along the view rays, sigma in delta of the clean samples"
                } else {
                    "area-uniform; noise along the true normals, sigma in delta of the clean samples"
                },
                "sharp": "s >= 0.75 (d < 1 delta)",
            }),
            summary,
            half_pipe,
            cases,
        };
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        crate::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}

fn print_summary(
    summary: &BTreeMap<String, BTreeMap<String, BTreeMap<String, Score>>>,
    half_pipe: &BTreeMap<String, HalfPipe>,
    cases: &[CaseResult],
) {
    println!(
        "| shapes | noise (δ) | field | recall | FPR | RMSE (δ) | SSE ratio | recall, concave |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (group, by_noise) in summary {
        for (noise, by_field) in by_noise {
            let n = cases
                .iter()
                .filter(|c| &c.group == group && format!("{}", c.noise) == *noise)
                .count();
            for (f, s) in by_field {
                println!(
                    "| {group} ({n}) | {noise} | {f} | {:.3} | {:.4} | {:.3} | {:.3} | {:.3} |",
                    s.recall, s.fpr, s.rmse, s.sse_ratio, s.recall_concave
                );
            }
        }
    }
    if summary.contains_key("meshes") {
        println!(
            "\n| mesh | noise (δ) | field | recall | FPR | RMSE (δ) | SSE ratio | recall, concave |"
        );
        println!("|---|---|---|---|---|---|---|---|");
        for c in cases.iter().filter(|c| c.group == "meshes") {
            for (f, r) in &c.fields {
                let s = r.score;
                println!(
                    "| {} | {} | {f} | {:.3} | {:.4} | {:.3} | {:.3} | {:.3} |",
                    c.source, c.noise, s.recall, s.fpr, s.rmse, s.sse_ratio, s.recall_concave
                );
            }
        }
    }
    if !half_pipe.is_empty() {
        println!(
            "\n| half-pipe field | mean SSE ratio 2δ–17δ | worst 3δ–17δ | 2δ | 4δ | 8δ | 17δ |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (f, h) in half_pipe {
            let at = |r: u32| h.ratios.iter().find(|x| x.0 == r).map_or(0.0, |x| x.1);
            println!(
                "| {f} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
                h.mean,
                h.max_3_17,
                at(2),
                at(4),
                at(8),
                at(17)
            );
        }
    }
}
