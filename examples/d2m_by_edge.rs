//! Splits each smoother's D2M by how far the point's clean sample lies from a sharp edge, so a
//! comparison shows where the error comes from (flat parts vs near edges).
//! Usage: cargo run --release --example d2m_by_edge -- MESH CLEAN_CLOUD OUT [OUT ...]
//! CLEAN_CLOUD and every OUT hold the same points in the same order (extra points after them,
//! such as Crease's edge clones, are ignored).

use std::path::PathBuf;

use crease::core::mesh::MeshIndex;
use crease::core::spatial::{delta, KdTree};
use crease::data::eval::d2m;
use crease::data::synth;
use crease::io::{read_cloud, read_mesh, ReadOptions};
use rayon::prelude::*;

const BINS: [f32; 6] = [0.0, 1.0, 2.0, 4.0, 8.0, f32::INFINITY];

fn main() {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    if args.len() < 3 {
        eprintln!("usage: d2m_by_edge MESH CLEAN_CLOUD OUT [OUT ...]");
        std::process::exit(2);
    }
    let mesh = read_mesh(&args[0]).unwrap_or_else(|e| panic!("{e}"));
    let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
    let index = MeshIndex::new(mesh).unwrap_or_else(|e| panic!("{e}"));
    let opts = ReadOptions::default();
    let clean = read_cloud(&args[1], &opts).unwrap_or_else(|e| panic!("{e}"));
    let d = delta(&clean.positions, &KdTree::new(&clean.positions));
    let dist: Vec<f32> = clean
        .positions
        .par_iter()
        .map(|p| {
            feats
                .iter()
                .map(|f| f.distance(*p))
                .fold(f32::INFINITY, f32::min)
                / d
        })
        .collect();
    let n = clean.len();
    let labels: Vec<String> = BINS
        .windows(2)
        .map(|w| format!("{}-{}δ", w[0], w[1]))
        .collect();
    println!("| output | {} |", labels.join(" | "));
    println!("|---|{}", "---|".repeat(labels.len()));
    let counts: Vec<usize> = BINS
        .windows(2)
        .map(|w| dist.iter().filter(|x| **x >= w[0] && **x < w[1]).count())
        .collect();
    println!(
        "| points | {} |",
        counts
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    for out in &args[2..] {
        let cloud = read_cloud(out, &opts).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
        let m = n.min(cloud.len());
        let e = d2m(&cloud.positions[..m], &index);
        let cells: Vec<String> = BINS
            .windows(2)
            .map(|w| {
                let v: Vec<f32> = (0..m)
                    .filter(|i| dist[*i] >= w[0] && dist[*i] < w[1])
                    .map(|i| e[i])
                    .collect();
                let mean = v.iter().sum::<f32>() / v.len().max(1) as f32;
                let max = v.iter().copied().fold(0.0, f32::max);
                format!("{mean:.2e} / {max:.2e}")
            })
            .collect();
        if std::env::var_os("D2M_WORST").is_some() {
            let mut idx: Vec<usize> = (0..m).collect();
            idx.sort_by(|a, b| e[*b].total_cmp(&e[*a]));
            for &i in idx.iter().take(15) {
                let p = cloud.positions[i];
                eprintln!(
                    "{i} {:.3} {:.3} {:.3} err {:.3} edge {:.1}δ",
                    p.x, p.y, p.z, e[i], dist[i]
                );
            }
        }
        let name = out.file_name().map(|s| s.to_string_lossy().into_owned());
        println!("| {} | {} |", name.unwrap_or_default(), cells.join(" | "));
    }
}
