//! Runs MLS projections and radial grids in a loop for profiling (perf record).
//! Usage: cargo run --release --example profile_mls -- [mls|grid]

use crease::core::mls::{Scratch, Surface};
use crease::core::sampling::sample_poisson;
use crease::core::shapes;
use crease::core::spatial::{delta, KdTree};
use crease::local::grid::{self, GridParams, RadialGrid};

fn main() {
    let what = std::env::args().nth(1).unwrap_or_else(|| "mls".into());
    let c = sample_poisson(&shapes::icosphere(1.0, 5), 100_000, 1);
    let n = c.normals.clone().unwrap_or_default();
    let tree = KdTree::new(&c.positions);
    let d = delta(&c.positions, &tree);
    let s = Surface::new(&c.positions, &n, &tree, 3.0 * d);
    let t = std::time::Instant::now();
    let mut acc = 0f32;
    let count;
    if what == "grid" {
        let params = GridParams::new(8.0 * d);
        let (mut sc, mut out) = (grid::spoke_scratch(), RadialGrid::default());
        count = 2000;
        for i in 0..count {
            grid::unfold_into(
                &s,
                c.positions[i * 37],
                n[i * 37],
                &params,
                &mut sc,
                &mut out,
            );
            acc += out.points[899].x;
        }
    } else {
        let mut sc = Scratch::default();
        count = 1_000_000;
        for i in 0..count {
            let k = i % c.positions.len();
            sc.invalidate();
            acc += s.project(c.positions[k], n[k], &mut sc).point.x;
        }
    }
    let dt = t.elapsed().as_secs_f64();
    println!(
        "{what}: {count} in {dt:.3}s = {:.0}/s on one thread ({acc})",
        count as f64 / dt
    );
}
