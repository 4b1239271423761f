//! The sharpness field (thesis §3.1-3.2): the model's neighbourhood representation (a Cartesian
//! heightmap, or normal angles or heights on a radial grid) around every point, fed in batches
//! to a CNN (ONNX); the output, clamped to [0,1], becomes the `sharpness` column.

use rayon::prelude::*;

use crate::core::progress::Progress;
use crate::features::infer::{InferError, Model};
use crate::local::representation::{self, Cloud, Spec};

/// The default model.
pub const DEFAULT_MODEL: &str = "sharpness-hm-stn";
/// Default neighbourhood radius, in δ of the input.
pub const DEFAULT_RADIUS: f32 = 8.0;
/// Points per inference batch.
const BATCH: usize = 512;

/// Sharpness in [0,1] for every point of `c`, with neighbourhoods of radius `radius`·δ.
pub fn compute(
    c: &Cloud,
    model: &Model,
    radius: f32,
    progress: &Progress,
) -> Result<Vec<f32>, InferError> {
    let spec = Spec::from_contract(&model.entry.representation).map_err(|message| {
        InferError::Representation {
            name: model.entry.name.clone(),
            message,
        }
    })?;
    let surface = c.surface();
    let (n, len, k) = (c.positions.len(), spec.len(), spec.size);
    let mut out = Vec::with_capacity(n);
    let mut input = vec![0f32; BATCH * len];
    for start in (0..n).step_by(BATCH) {
        if progress.is_cancelled() {
            break;
        }
        let b = BATCH.min(n - start);
        input[..b * len]
            .par_chunks_mut(len)
            .enumerate()
            .for_each_init(representation::Scratch::default, |s, (j, row)| {
                let i = start + j;
                representation::build_into(&spec, c, &surface, i, radius, 0.0, 0, s, row);
            });
        let y = model.run(&[b, 1, k, k], &input[..b * len])?;
        out.extend(y.iter().take(b).map(|v| v.clamp(0.0, 1.0)));
        progress.report("sharpness", out.len() as f32 / n as f32);
    }
    out.resize(n, 0.0);
    Ok(out)
}
