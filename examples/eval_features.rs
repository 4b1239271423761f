//! Segmentation and edge-graph evaluation (issue #4): for CAD meshes at noise 0 and 1.5δ,
//! the number of patches against the true number of smooth faces, and the edge graph's
//! precision (vertices within 1δ of a true sharp edge) and coverage (fraction of true edge
//! length within 2δ of the graph). δ is that of the clean samples. Each cloud is scored with
//! the CNN sharpness field and, as a reference, with the exact ground truth.
//!
//! A third row per cloud scores the graph `chains::link` makes of the edge points that the
//! default smoothing (sheets) places; `--points-only` runs that row alone.
//!
//! `cargo run --release --example eval_features -- ../shared/data/meshes [points] [--points-only]`

use std::collections::HashMap;
use std::path::Path;

use crease::core::cloud::AttrData;
use crease::core::mesh::TriMesh;
use crease::core::progress::Progress;
use crease::core::sampling::{self, SampleMethod};
use crease::core::spatial::{delta, KdTree};
use crease::data::synth::{self, Feature};
use crease::features::chains;
use crease::features::edges::EdgeGraph;
use crease::features::segment::SegmentMethod;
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

/// The graph `chains::link` makes of the edge points of the default smoothing of `c`:
/// ((vertices, corners), precision within 1δ, coverage within 2δ).
fn edge_point_graph(
    c: &crease::core::cloud::PointCloud,
    feats: &[Feature],
    d: f32,
    progress: &Progress,
) -> ((usize, usize), f32, f32) {
    let sm = Stage::default_of("smooth").expect("smooth stage");
    let out = pipeline::run(c.clone(), &[sm], progress)
        .expect("smooth")
        .cloud;
    let e = out.attribute("edge").expect("edge attribute");
    let nrm = out.normals.as_ref().expect("normals");
    let (pts, ns): (Vec<Vec3>, Vec<Vec3>) = (0..out.len())
        .filter(|&i| e.get_f32(i) > 0.5)
        .map(|i| (out.positions[i], nrm[i]))
        .unzip();
    let din = delta(&c.positions, &KdTree::new(&c.positions));
    let g = chains::link(&pts, &ns, din);
    let (prec, cov) = graph_scores(&g, feats, d);
    let corners = g.corner.iter().filter(|&&c| c).count();
    ((g.points.len(), corners), prec, cov)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let points_only = args.iter().any(|a| a == "--points-only");
    let dir = args.get(1).map_or("../shared/data/meshes", String::as_str);
    let points: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let meshes = [
        "cad_fandisk.obj",
        "cad_angle-block.stl",
        "cad_octagonal-pocket.stl",
        "cad_pump-part.obj",
    ];
    let progress = Progress::hidden();
    println!("| mesh | noise | field | true faces (≥1% area) | patches weights | patches flood | graph vertices | corners | within 1δ | edge length covered (2δ) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for name in meshes {
        let m = crease::io::read_mesh(&Path::new(dir).join(name)).expect("mesh");
        let (faces_all, faces_big) = true_faces(&m);
        let feats = synth::mesh_features(&m, synth::DIHEDRAL_DEGREES);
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
            // The graph of the edge points the default smoothing places.
            let (n, prec, cov) = edge_point_graph(&c, &feats, d, &progress);
            println!(
                "| {} | {noise}δ | smoothing's edge points | {faces_all} ({faces_big}) | – | – | {} | {} | {prec:.2} | {cov:.2} |",
                name.split('.').next().unwrap_or(name),
                n.0,
                n.1,
            );
            if points_only {
                continue;
            }
            let sharp = Stage::Sharpness {
                model: "sharpness-hm-stn".into(),
                radius: 8.0,
                refine: false,
            };
            let cnn = pipeline::run(c.clone(), &[sharp], &progress)
                .expect("model")
                .cloud;
            let mut exact = c.clone();
            exact
                .set_attribute("sharpness", AttrData::F32(gt.clone()))
                .expect("gt");
            for (field, cloud) in [("cnn", cnn), ("exact", exact)] {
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
                };
                let (kw, kf) = (count(SegmentMethod::Weights), count(SegmentMethod::Flood));
                let edges = Stage::default_of("edges").expect("edges stage");
                let g = pipeline::run(cloud.clone(), &[edges], &progress)
                    .expect("edges")
                    .graph
                    .expect("graph");
                let (prec, cov) = graph_scores(&g, &feats, d);
                println!(
                    "| {} | {noise}δ | {field} | {faces_all} ({faces_big}) | {kw} | {kf} | {} | {} | {:.2} | {:.2} |",
                    name.split('.').next().unwrap_or(name),
                    g.points.len(),
                    g.corner.iter().filter(|&&c| c).count(),
                    prec,
                    cov
                );
            }
        }
    }
}
