//! The sharpness field (thesis §3.1-3.2): a Cartesian heightmap around every point, fed in
//! batches to a CNN (ONNX); the output, clamped to [0,1], becomes the `sharpness` column.

use glam::Vec3;
use rayon::prelude::*;

use crate::heightmap::{self, Frame, HeightmapParams, MAX_NEIGHBOURS_SHARPNESS};
use crate::infer::{InferError, Model};
use crate::progress::Progress;
use crate::spatial::{delta, KdTree};

/// The default model.
pub const DEFAULT_MODEL: &str = "sharpness-hm-stn";
/// Default heightmap radius, in δ of the input.
pub const DEFAULT_RADIUS: f32 = 8.0;
/// Points per inference batch.
const BATCH: usize = 512;

/// Sharpness in [0,1] for every point, with heightmaps of radius `radius`·δ.
pub fn compute(
    positions: &[Vec3],
    normals: &[Vec3],
    model: &Model,
    radius: f32,
    progress: &Progress,
) -> Result<Vec<f32>, InferError> {
    let tree = KdTree::new(positions);
    let d = delta(positions, &tree);
    let k = model
        .entry
        .representation
        .get("size")
        .and_then(|v| v.as_u64())
        .unwrap_or(64) as usize;
    let params = HeightmapParams {
        size: k,
        radius: radius * d,
        max_neighbours: MAX_NEIGHBOURS_SHARPNESS,
        seed: 0,
    };
    let n = positions.len();
    let mut out = Vec::with_capacity(n);
    let mut input = vec![0f32; BATCH * k * k];
    for start in (0..n).step_by(BATCH) {
        if progress.is_cancelled() {
            break;
        }
        let b = BATCH.min(n - start);
        input[..b * k * k]
            .par_chunks_mut(k * k)
            .enumerate()
            .for_each_init(heightmap::Scratch::default, |s, (j, img)| {
                let i = start + j;
                let f = Frame::new(positions[i], normals[i], 0.0);
                heightmap::sparse_into(positions, Some(normals), &tree, i, &f, &params, s, img);
            });
        let y = model.run(&[b, 1, k, k], &input[..b * k * k])?;
        out.extend(y.iter().take(b).map(|v| v.clamp(0.0, 1.0)));
        progress.report("sharpness", out.len() as f32 / n as f32);
    }
    out.resize(n, 0.0);
    Ok(out)
}
