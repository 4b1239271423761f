//! Evaluates a sharpness model against exact ground truth and prints markdown tables
//! (docs/results.md): the half-pipe over radii 2δ..17δ (thesis Tables 2-4), fandisk MSE at
//! noise 0/1.5δ/3δ (Table 1), unseen CAD meshes, a PCA surface-variation baseline, and speed.
//! Usage: cargo run --release --example eval_sharpness -- [MODEL] [RADIUS] [MESH_DIR]

use std::path::PathBuf;
use std::time::Instant;

use crease::core::mesh::TriMesh;
use crease::core::normals;
use crease::core::progress::Progress;
use crease::core::sampling;
use crease::core::spatial::{delta, KdTree};
use crease::data::synth::{self, Shape};
use crease::features::sharpness;
use glam::{Mat3, Vec3};
use rayon::prelude::*;

struct Case {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    gt: Vec<f32>,
}

fn noisy(
    mut cloud: crease::core::cloud::PointCloud,
    features: &[synth::Feature],
    segments: bool,
    noise: f32,
    seed: u64,
) -> Case {
    let d = synth::attach_ground_truth(&mut cloud, features, segments);
    let gt = cloud
        .attribute_f32("sharpness_gt")
        .unwrap_or_default()
        .to_vec();
    sampling::add_normal_noise(&mut cloud, noise * d, seed);
    let tree = KdTree::new(&cloud.positions);
    let normals = normals::compute(
        &cloud.positions,
        &tree,
        normals::DEFAULT_K,
        &Progress::hidden(),
    );
    Case {
        positions: cloud.positions,
        normals,
        gt,
    }
}

/// Surface variation λ0/(λ0+λ1+λ2) within `radius`·δ, scaled by 3 and clamped to [0,1].
fn pca_baseline(c: &Case, radius: f32) -> Vec<f32> {
    let tree = KdTree::new(&c.positions);
    let r = radius * delta(&c.positions, &tree);
    c.positions
        .par_iter()
        .map(|p| {
            let nb = tree.within(*p, r);
            if nb.len() < 4 {
                return 0.0;
            }
            let mean = nb.iter().map(|&i| c.positions[i as usize]).sum::<Vec3>() / nb.len() as f32;
            let mut cov = Mat3::ZERO;
            for &i in &nb {
                let d = c.positions[i as usize] - mean;
                cov += Mat3::from_cols(d * d.x, d * d.y, d * d.z);
            }
            let (l, _) = normals::sym_eigen(cov);
            let sum = (l[0] + l[1] + l[2]).max(1e-30);
            (3.0 * l[0] / sum).clamp(0.0, 1.0)
        })
        .collect()
}

fn sse(pred: &[f32], gt: &[f32]) -> f64 {
    pred.iter()
        .zip(gt)
        .map(|(p, g)| ((p - g) as f64).powi(2))
        .sum()
}

/// Share of the squared error that falls on points with zero ground truth (false positives).
fn fp_share(pred: &[f32], gt: &[f32]) -> f64 {
    let fp: f64 = pred
        .iter()
        .zip(gt)
        .filter(|(_, g)| **g == 0.0)
        .map(|(p, _)| (*p as f64).powi(2))
        .sum();
    fp / sse(pred, gt).max(1e-12)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| sharpness::DEFAULT_MODEL.into());
    let radius: f32 = args
        .get(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(sharpness::DEFAULT_RADIUS);
    let meshes = PathBuf::from(
        args.get(3)
            .cloned()
            .unwrap_or_else(|| "../shared/data/meshes".into()),
    );
    let model = crease::features::infer::cached(&name).unwrap_or_else(|e| panic!("{e}"));
    let hidden = Progress::hidden();
    let run = |c: &Case, r: f32| {
        let tree = crease::core::spatial::KdTree::new(&c.positions);
        let cloud = crease::local::representation::Cloud {
            positions: &c.positions,
            normals: &c.normals,
            tree: &tree,
            delta: crease::core::spatial::delta(&c.positions, &tree),
        };
        sharpness::compute(&cloud, &model, r, &hidden).unwrap_or_else(|e| panic!("{e}"))
    };

    println!("### Half-pipe, 20,000 area-uniform points, no noise (`synth half-pipe --seed 1`)\n");
    println!("Total squared error against the exact ground truth, by neighbourhood radius.\n");
    println!("| radius (δ) | all-zero | {name} | ratio | PCA baseline | ratio |");
    println!("|---|---|---|---|---|---|");
    let (c, f) = synth::sample_shape(Shape::HalfPipe, 20_000, 1);
    let hp = noisy(c, &f, false, 0.0, 1);
    let zero = sse(&vec![0.0; hp.gt.len()], &hp.gt);
    let (mut ratios, mut base_ratios) = (Vec::new(), Vec::new());
    for r in 2..=17 {
        let m = sse(&run(&hp, r as f32), &hp.gt);
        let b = sse(&pca_baseline(&hp, r as f32), &hp.gt);
        ratios.push(m / zero);
        base_ratios.push(b / zero);
        println!(
            "| {r} | {zero:.1} | {m:.1} | {:.3} | {b:.1} | {:.3} |",
            m / zero,
            b / zero
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!(
        "| mean | | | **{:.3}** (max {:.3}) | | {:.3} (max {:.3}) |\n",
        mean(&ratios),
        max(&ratios),
        mean(&base_ratios),
        max(&base_ratios)
    );

    println!("### CAD meshes, 20,000 area-uniform points, ground truth from dihedral angles > 30°, radius {radius}δ\n");
    println!(
        "| mesh | noise (δ) | all-zero SSE | {name} SSE | ratio | MSE | share on s=0 | PCA baseline SSE | ratio |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let cases: [(&str, &[f32]); 4] = [
        ("cad_fandisk.obj", &[0.0, 1.5, 3.0]),
        ("cad_angle-block.stl", &[0.0, 1.5]),
        ("cad_octagonal-pocket.stl", &[0.0, 1.5]),
        ("cad_pump-part.obj", &[0.0, 1.5]),
    ];
    for (file, noises) in cases {
        let mesh: TriMesh = match crease::io::read_mesh(&meshes.join(file)) {
            Ok(m) => m,
            Err(e) => {
                println!("| {file} | | {e} | | | | | | |");
                continue;
            }
        };
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        for &noise in noises {
            let cloud = sampling::sample_uniform(&mesh, 20_000, 2);
            let c = noisy(cloud, &feats, true, noise, 3);
            let z = sse(&vec![0.0; c.gt.len()], &c.gt);
            let p = run(&c, radius);
            let m = sse(&p, &c.gt);
            let b = sse(&pca_baseline(&c, radius), &c.gt);
            println!(
                "| {file} | {noise} | {z:.1} | {m:.1} | {:.3} | {:.5} | {:.2} | {b:.1} | {:.3} |",
                m / z,
                m / c.gt.len() as f64,
                fp_share(&p, &c.gt),
                b / z
            );
        }
    }

    let (c, f) = synth::sample_shape(Shape::Cubes, 100_000, 4);
    let big = noisy(c, &f, false, 0.0, 4);
    let t = Instant::now();
    let _ = run(&big, radius);
    println!("\nSpeed: sharpness of 100,000 points (radius {radius}δ, representation + CNN) in {:.1} s on this machine.", t.elapsed().as_secs_f64());
}
