//! The sharpness field (thesis §3.1-3.2): the model's neighbourhood representation (a Cartesian
//! heightmap, or normal angles or heights on a radial grid) around every point, fed in batches
//! to a CNN (ONNX); the output, clamped to [0,1], becomes the `sharpness` column.

use rayon::prelude::*;

use crate::core::progress::Progress;
use crate::features::infer::{InferError, Model};
use crate::local::representation::{self, Cloud, Spec};

/// The default model: the generated-parts CNN on 32×32 heightmaps, best on the generated test
/// split with its field refined (docs/results.md, stop 45).
pub const DEFAULT_MODEL: &str = "sharpness-hm-cadgen-cut";
/// Whether the field is refined from the faces of each neighbourhood by default
/// (`crease_distance::refine`).
pub const DEFAULT_REFINE: bool = true;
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
    let all: Vec<u32> = (0..c.positions.len() as u32).collect();
    compute_at(c, model, radius, &all, progress)
}

/// The field at the points `at` of the cloud only (one value per index, in that order), with
/// neighbourhoods of radius `radius`·δ over the whole cloud.
pub fn compute_at(
    c: &Cloud,
    model: &Model,
    radius: f32,
    at: &[u32],
    progress: &Progress,
) -> Result<Vec<f32>, InferError> {
    let spec = Spec::from_contract(&model.entry.representation).map_err(|message| {
        InferError::Representation {
            name: model.entry.name.clone(),
            message,
        }
    })?;
    let surface = c.surface();
    let (n, len, k) = (at.len(), spec.len(), spec.size);
    let mut out = Vec::with_capacity(n);
    let mut input = vec![0f32; BATCH.min(n.max(1)) * len];
    for start in (0..n).step_by(BATCH) {
        if progress.is_cancelled() {
            break;
        }
        let b = BATCH.min(n - start);
        input[..b * len]
            .par_chunks_mut(len)
            .enumerate()
            .for_each_init(representation::Scratch::default, |s, (j, row)| {
                let i = at[start + j] as usize;
                representation::build_into(&spec, c, &surface, i, radius, 0.0, 0, s, row);
            });
        let y = model.run(&[b, 1, k, k], &input[..b * len])?;
        out.extend(y.iter().take(b).map(|v| v.clamp(0.0, 1.0)));
        progress.report("sharpness", out.len() as f32 / n as f32);
    }
    out.resize(n, 0.0);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::normals;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;
    use crate::core::spatial::{delta, KdTree};
    use crate::features::infer;
    use glam::Vec3;

    fn field(positions: &[Vec3], model: &str, refine: bool) -> Vec<f32> {
        let tree = KdTree::new(positions);
        let nrm = normals::compute(positions, &tree, normals::DEFAULT_K, &Progress::hidden());
        let c = Cloud {
            positions,
            normals: &nrm,
            tree: &tree,
            delta: delta(positions, &tree),
        };
        let m = infer::cached(model).unwrap();
        let s = compute(&c, &m, DEFAULT_RADIUS, &Progress::hidden()).unwrap();
        if refine {
            crate::features::crease_distance::refine(
                &c,
                &s,
                crate::features::crease_distance::DEFAULT_GATE,
                &Progress::hidden(),
            )
        } else {
            s
        }
    }

    /// Largest sharpness on a sphere and inside a plane patch.
    fn flat_maxima(model: &str, refine: bool) -> (f32, f32) {
        let sphere = sample_uniform(&shapes::icosphere(1.0, 5), 20_000, 1).positions;
        let s = field(&sphere, model, refine);
        let on_sphere = s.iter().copied().fold(0.0, f32::max);
        // A plane patch: its open border is not a feature either, but a border looks like
        // half a neighbourhood; the inside (beyond one radius of the border) must be flat.
        let mut rng = crate::core::seed::run_rng(3);
        use rand::Rng;
        let plane: Vec<Vec3> = (0..20_000)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    0.0,
                )
            })
            .collect();
        let s = field(&plane, model, refine);
        let d = delta(&plane, &KdTree::new(&plane));
        let inner = (1.0 - (DEFAULT_RADIUS + 1.0) * d).max(0.0);
        let in_plane = plane
            .iter()
            .zip(&s)
            .filter(|(p, _)| p.x.abs() < inner && p.y.abs() < inner)
            .map(|(_, s)| *s)
            .fold(0.0, f32::max);
        (on_sphere, in_plane)
    }

    #[test]
    fn the_default_field_keeps_a_sphere_and_the_inside_of_a_plane_below_0_1() {
        // The cut model alone reaches 0.34 inside the plane (a uniform sample has clumps and
        // voids); refined, a neighbourhood that is one face gets 0.
        let (sphere, plane) = flat_maxima(DEFAULT_MODEL, DEFAULT_REFINE);
        assert!(sphere < 0.1, "sphere: max sharpness {sphere}");
        assert!(plane < 0.1, "plane: max sharpness {plane} inside");
    }

    #[test]
    fn the_l1_generated_parts_model_keeps_a_sphere_and_the_inside_of_a_plane_below_0_1() {
        let (sphere, plane) = flat_maxima("sharpness-hm-cadgen", false);
        assert!(sphere < 0.1, "sphere: max sharpness {sphere}");
        assert!(plane < 0.1, "plane: max sharpness {plane} inside");
        // The others do not alone (`sharpness-hm-stn`: 0.22 on the sphere when this was
        // written; the cut model 0.34 inside the plane).
        for model in [
            "sharpness-hm-stn",
            "sharpness-hm-cadgen-mse",
            "sharpness-hm-cadgen-flip",
            "sharpness-hm-cadgen-cut",
        ] {
            let (sphere, plane) = flat_maxima(model, false);
            eprintln!("{model}: sphere {sphere}, plane {plane}");
        }
    }
}
