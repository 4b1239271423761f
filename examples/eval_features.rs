//! Segmentation and edge-graph evaluation (issue #4): for CAD meshes at noise 0 and 1.5δ,
//! the number of patches against the true number of smooth faces, and the edge graph's
//! precision (vertices within 1δ of a true sharp edge) and coverage (fraction of true edge
//! length within 2δ of the graph). δ is that of the clean samples. Each cloud is scored with
//! the CNN sharpness field and, as a reference, with the exact ground truth.
//!
//! The graph is scored as the `edges` stage builds it: `creases` (the default smoothing's edge
//! points linked) and `trace` (Algorithm 5) on the model's field and on the exact one.
//! `--parts N` scores the first N generated parts of the folder (exact curves) instead of the
//! repo's meshes; `--graphs-only` skips segmentation; `--model NAME[+refine]` picks the field.
//!
//! `cargo run --release --example eval_features -- ../shared/data/meshes [points] [--parts N]
//! [--graphs-only] [--model NAME[+refine]]`

use std::collections::HashMap;
use std::path::Path;

use crease::core::cloud::{AttrData, PointCloud};
use crease::core::mesh::TriMesh;
use crease::core::progress::Progress;
use crease::core::sampling::{self, SampleMethod};
use crease::core::spatial::{delta, KdTree};
use crease::data::dataset;
use crease::data::synth::{self, Feature};
use crease::features::edges::{self, EdgeGraph};
use crease::features::segment::SegmentMethod;
use crease::features::sharpness;
use crease::pipeline::{self, Stage};
use glam::Vec3;

/// Smooth faces of a mesh: triangle components joined across edges with a dihedral angle of at
/// most 30°; returns (all components, components with ≥ 1% of the area).
fn true_faces(m: &TriMesh) -> (usize, usize) {
    let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (f, t) in m.faces.iter().enumerate() {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            by_edge.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let cos = synth::DIHEDRAL_DEGREES.to_radians().cos();
    let mut parent: Vec<usize> = (0..m.faces.len()).collect();
    fn find(p: &mut [usize], x: usize) -> usize {
        let mut r = x;
        while p[r] != r {
            r = p[r];
        }
        let mut x = x;
        while p[x] != r {
            let n = p[x];
            p[x] = r;
            x = n;
        }
        r
    }
    for fs in by_edge.values() {
        for i in 0..fs.len() {
            for j in i + 1..fs.len() {
                if m.face_normal(fs[i]).dot(m.face_normal(fs[j])) >= cos {
                    let (a, b) = (find(&mut parent, fs[i]), find(&mut parent, fs[j]));
                    parent[a] = b;
                }
            }
        }
    }
    let mut area: HashMap<usize, f64> = HashMap::new();
    for f in 0..m.faces.len() {
        let r = find(&mut parent, f);
        *area.entry(r).or_default() += m.face_area(f) as f64;
    }
    let total: f64 = area.values().sum();
    (
        area.len(),
        area.values().filter(|&&a| a >= 0.01 * total).count(),
    )
}

fn seg_dist(p: Vec3, a: Vec3, b: Vec3) -> f32 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(1e-30)).clamp(0.0, 1.0);
    p.distance(a + ab * t)
}

/// (precision within 1δ, coverage within 2δ) of a graph against feature segments.
fn graph_scores(g: &EdgeGraph, feats: &[Feature], d: f32) -> (f32, f32) {
    let segs: Vec<(Vec3, Vec3)> = feats
        .iter()
        .filter_map(|f| match f {
            Feature::Segment(a, b) => Some((*a, *b)),
            _ => None,
        })
        .collect();
    if g.points.is_empty() || segs.is_empty() {
        return (0.0, 0.0);
    }
    let near = g
        .points
        .iter()
        .filter(|p| segs.iter().any(|&(a, b)| seg_dist(**p, a, b) < d))
        .count();
    let mids: Vec<Vec3> = g
        .edges
        .iter()
        .flat_map(|&[u, v]| {
            let (a, b) = (g.points[u as usize], g.points[v as usize]);
            (0..=4).map(move |k| a + (b - a) * (k as f32 / 4.0))
        })
        .collect();
    let tree = KdTree::new(&mids);
    let (mut total, mut covered) = (0.0f32, 0.0f32);
    for &(a, b) in &segs {
        let len = a.distance(b);
        let n = (len / (0.5 * d)).ceil().max(1.0) as usize;
        for k in 0..n {
            let p = a + (b - a) * ((k as f32 + 0.5) / n as f32);
            total += len / n as f32;
            if tree
                .knn(p, 1)
                .first()
                .is_some_and(|&(_, d2)| d2.sqrt() < 2.0 * d)
            {
                covered += len / n as f32;
            }
        }
    }
    (
        near as f32 / g.points.len() as f32,
        covered / total.max(1e-30),
    )
}

/// The graph of the `edges` stage with `method` on `c` (its own field, if any, else `model`):
/// (vertices, corners, precision within 1δ, coverage within 2δ).
fn stage_graph(
    c: &PointCloud,
    method: edges::EdgeMethod,
    model: &str,
    feats: &[Feature],
    d: f32,
    progress: &Progress,
) -> (usize, usize, f32, f32) {
    let stage = Stage::Edges {
        method,
        step: edges::DEFAULT_STEP,
        threshold: edges::DEFAULT_THRESHOLD,
        model: model.into(),
    };
    let g = pipeline::run(c.clone(), &[stage], progress)
        .expect("edges")
        .graph
        .expect("graph");
    let (prec, cov) = graph_scores(&g, feats, d);
    let corners = g.corner.iter().filter(|&&c| c).count();
    (g.points.len(), corners, prec, cov)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(String::as_str)
    };
    let graphs_only = args.iter().any(|a| a == "--graphs-only");
    let dir = args.get(1).map_or("../shared/data/meshes", String::as_str);
    let points: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    // `--model NAME[+refine]`: the field `trace` reads (default: the pipeline's default).
    let spec = flag("--model").unwrap_or(sharpness::DEFAULT_MODEL);
    let (model, refine) = match spec.strip_suffix("+refine") {
        Some(m) => (m, true),
        None => (spec, false),
    };
    // `--parts N`: the first N generated parts of `dir` (NAME.obj + NAME.curves.ply) instead
    // of the repo meshes; their exact curves are the truth.
    let parts: Option<usize> = flag("--parts").and_then(|s| s.parse().ok());
    let names: Vec<String> = match parts {
        Some(n) => {
            let mut v: Vec<String> = std::fs::read_dir(dir)
                .expect("parts folder")
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|f| {
                    f.ends_with(".obj")
                        && Path::new(dir)
                            .join(f)
                            .with_extension("curves.ply")
                            .is_file()
                })
                .collect();
            v.sort();
            v.truncate(n);
            v
        }
        None => [
            "cad_fandisk.obj",
            "cad_angle-block.stl",
            "cad_octagonal-pocket.stl",
            "cad_pump-part.obj",
        ]
        .map(String::from)
        .to_vec(),
    };
    let progress = Progress::hidden();
    println!("| mesh | noise | graph | true faces (≥1% area) | patches weights | patches flood | graph vertices | corners | within 1δ | edge length covered (2δ) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for name in &names {
        let path = Path::new(dir).join(name);
        let (m, feats, _) = dataset::read_part(&path).expect("mesh");
        let (faces_all, faces_big) = true_faces(&m);
        let short = name.split('.').next().unwrap_or(name);
        for noise in [0.0f32, 1.5] {
            let mut c = sampling::sample_mesh(&m, points, 1, SampleMethod::Uniform);
            let d = delta(&c.positions, &KdTree::new(&c.positions));
            let gt = synth::ground_truth_segments(&c.positions, &feats, d);
            if noise > 0.0 {
                sampling::add_normal_noise(&mut c, noise * d, 1);
            }
            c.normals = None;
            let c = pipeline::run(c, &[Stage::Normals { k: 30 }], &progress)
                .expect("normals")
                .cloud;
            let row = |label: &str, patches: (String, String), g: (usize, usize, f32, f32)| {
                println!(
                    "| {short} | {noise}δ | {label} | {faces_all} ({faces_big}) | {} | {} | {} | {} | {:.2} | {:.2} |",
                    patches.0, patches.1, g.0, g.1, g.2, g.3
                );
            };
            let dash = || ("–".to_string(), "–".to_string());
            let g = stage_graph(&c, edges::EdgeMethod::Creases, model, &feats, d, &progress);
            row("creases", dash(), g);
            let sharp = Stage::Sharpness {
                model: model.into(),
                radius: sharpness::DEFAULT_RADIUS,
                refine,
            };
            let cnn = pipeline::run(c.clone(), &[sharp], &progress)
                .expect("model")
                .cloud;
            let mut exact = c.clone();
            exact
                .set_attribute("sharpness", AttrData::F32(gt.clone()))
                .expect("gt");
            for (field, cloud) in [(spec, cnn), ("exact", exact)] {
                let patches = if graphs_only {
                    dash()
                } else {
                    let count = |method| {
                        let mut stage = Stage::default_of("segment").expect("segment stage");
                        if let Stage::Segment { method: m, .. } = &mut stage {
                            *m = method;
                        }
                        let cl = pipeline::run(cloud.clone(), &[stage], &progress)
                            .expect("segment")
                            .cloud;
                        let patch = cl.attribute("patch").expect("patch");
                        (0..patch.len())
                            .map(|i| patch.get_f32(i) as u32)
                            .max()
                            .map_or(0, |k| k + 1)
                            .to_string()
                    };
                    (count(SegmentMethod::Weights), count(SegmentMethod::Flood))
                };
                let g = stage_graph(
                    &cloud,
                    edges::EdgeMethod::Trace,
                    model,
                    &feats,
                    d,
                    &progress,
                );
                row(&format!("trace, {field} field"), patches, g);
            }
        }
    }
}
