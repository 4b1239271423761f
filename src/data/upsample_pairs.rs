//! Paired heightmaps for super-resolution (thesis §5.2.1): each mesh is sampled by Poisson disk
//! at several densities, normals come from PCA on the sparse cloud (as inference computes
//! them), and each picked point yields a sparse heightmap of its neighbours (§5.2.1.1) and the
//! dense heightmap of the mesh ray-cast in the same frame (§5.2.1.2). Written as NPY plus JSON.

use std::path::{Path, PathBuf};

use rand::seq::index::sample;
use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::mesh::MeshIndex;
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::sampling;
use crate::core::seed::{point_rng, run_rng};
use crate::core::spatial::{delta, KdTree};
use crate::io::IoError;
use crate::local::heightmap::{self, Frame, HeightmapParams, Scratch, MAX_NEIGHBOURS_SPARSE};

/// Version of the pair generator; bump when the contract or the sampling changes.
pub const GENERATOR_VERSION: u32 = 1;

/// Dense rays reach this many radii each way; pixels with no hit hold 0 (masked in training).
pub const DENSE_REACH: f32 = 1.0;

/// Settings of a paired dataset.
#[derive(Debug, Clone, Serialize)]
pub struct PairSpec {
    /// Poisson-disk sample sizes per mesh (thesis Table 7: 625 to 20,000).
    pub densities: Vec<usize>,
    /// Pairs taken from each sampled cloud.
    pub per_cloud: usize,
    /// Heightmap radii r in δ of the sparse cloud, one drawn per pair.
    pub radii: Vec<f32>,
    /// Image side k in pixels.
    pub size: usize,
    /// Run seed.
    pub seed: u64,
    /// Training meshes.
    pub meshes: Vec<PathBuf>,
}

/// One sampled cloud of the dataset.
#[derive(Debug, Clone, Serialize)]
pub struct CloudInfo {
    /// Mesh file name.
    pub source: String,
    /// Points sampled.
    pub points: usize,
    /// δ of the sparse cloud (input units).
    pub delta: f32,
    /// First row of this cloud in the arrays.
    pub first: usize,
    /// Rows from this cloud.
    pub rows: usize,
}

/// Pairs in memory: `x` sparse and `y` dense maps (k·k each), the radius of each row in δ.
#[derive(Default)]
pub struct Pairs {
    /// Sparse heightmaps: height/r + 1 where occupied, 0 where empty.
    pub x: Vec<f32>,
    /// Dense heightmaps: height/r + 1 where a ray hit, 0 where none did.
    pub y: Vec<f32>,
    /// Radius of each row, in δ.
    pub r: Vec<f32>,
}

/// The representation contract of the pairs (copied into the manifest of a model trained on
/// them; `features::upsample` builds its inputs to the same contract).
pub fn contract(size: usize) -> serde_json::Value {
    serde_json::json!({
        "name": "sparse-heightmap",
        "size": size,
        "max_neighbours": MAX_NEIGHBOURS_SPARSE,
        "sigma": "5 r / k",
        "offset": 1.0,
        "empty": 0.0,
        "normals": "oriented PCA, k = 30, back-facing neighbours culled",
        "radius_unit": "delta of the input cloud (median nearest-neighbour distance)",
        "tangent_frame": "glam any_orthonormal_pair rotated by a random angle (training) / 0 (inference)",
        "target": "dense heightmap by two-sided ray casting, height / r + 1, 0 where no ray hits within r",
    })
}

/// The rows of one mesh at one density.
fn cloud_rows(
    spec: &PairSpec,
    mesh: &MeshIndex,
    name: &str,
    n: usize,
    cseed: u64,
) -> (Pairs, CloudInfo) {
    let k = spec.size;
    let cloud = sampling::sample_poisson(mesh.mesh(), n, cseed);
    let pos = &cloud.positions;
    let tree = KdTree::new(pos);
    let nrm = normals::compute(pos, &tree, normals::DEFAULT_K, &Progress::hidden());
    let d = delta(pos, &tree);
    let take = spec.per_cloud.min(pos.len());
    let mut pick = sample(&mut run_rng(cseed), pos.len(), take).into_vec();
    pick.sort_unstable();
    let mut x = vec![0f32; take * k * k];
    let mut y = vec![0f32; take * k * k];
    let mut r = vec![0f32; take];
    x.par_chunks_mut(k * k)
        .zip(y.par_chunks_mut(k * k))
        .zip(r.par_iter_mut())
        .zip(pick.par_iter())
        .for_each(|(((xs, ys), rad), &i)| {
            let mut rng = point_rng(cseed, i as u64);
            *rad = spec.radii[rng.random_range(0..spec.radii.len())];
            let angle = rng.random_range(0.0..std::f32::consts::TAU);
            let f = Frame::new(pos[i], nrm[i], angle);
            let p = HeightmapParams {
                size: k,
                radius: *rad * d,
                max_neighbours: MAX_NEIGHBOURS_SPARSE,
                seed: cseed,
            };
            let mut s = Scratch::default();
            heightmap::sparse_into(pos, Some(&nrm), &tree, i, &f, &p, &mut s, xs);
            heightmap::dense_into(mesh, &f, &p, DENSE_REACH, 0.0, ys, None);
        });
    let info = CloudInfo {
        source: name.to_string(),
        points: pos.len(),
        delta: d,
        first: 0,
        rows: take,
    };
    (Pairs { x, y, r }, info)
}

/// Builds the pairs in memory, mesh by mesh and density by density; the rows do not depend on
/// the thread count.
pub fn build(spec: &PairSpec, progress: &Progress) -> Result<(Pairs, Vec<CloudInfo>), IoError> {
    let mut out = Pairs::default();
    let mut infos = Vec::new();
    let total = spec.meshes.len() * spec.densities.len();
    for (mi, path) in spec.meshes.iter().enumerate() {
        let mesh = crate::io::read_mesh(path)?;
        let index = MeshIndex::new(mesh).map_err(|e| IoError::Malformed {
            path: path.clone(),
            message: format!("{e}; ray casting needs a mesh with non-degenerate triangles"),
        })?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        for (di, &n) in spec.densities.iter().enumerate() {
            if progress.is_cancelled() {
                return Ok((out, infos));
            }
            let cseed = point_rng(spec.seed, (mi * 64 + di) as u64).random::<u64>();
            let (p, mut info) = cloud_rows(spec, &index, &name, n, cseed);
            info.first = out.r.len();
            out.x.extend(p.x);
            out.y.extend(p.y);
            out.r.extend(p.r);
            infos.push(info);
            let done = mi * spec.densities.len() + di + 1;
            progress.report("dataset: clouds", done as f32 / total.max(1) as f32);
        }
    }
    Ok((out, infos))
}

fn dataset_id(spec: &PairSpec) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(spec).unwrap_or_default().hash(&mut h);
    GENERATOR_VERSION.hash(&mut h);
    format!("up-v{GENERATOR_VERSION}-{:016x}", h.finish())
}

/// Builds and writes `x.npy` and `y.npy` [n,1,k,k], `radius.npy` [n] and `meta.json` into `dir`.
pub fn write(
    spec: &PairSpec,
    dir: &Path,
    progress: &Progress,
) -> Result<serde_json::Value, IoError> {
    std::fs::create_dir_all(dir).map_err(|source| IoError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let (p, sources) = build(spec, progress)?;
    let (n, k) = (p.r.len(), spec.size);
    let npy = |name: &str, shape: &[usize], v: &[f32]| {
        crate::io::write_atomic(&dir.join(name), &crate::io::npy::f32_bytes(shape, v))
    };
    npy("x.npy", &[n, 1, k, k], &p.x)?;
    npy("y.npy", &[n, 1, k, k], &p.y)?;
    npy("radius.npy", &[n], &p.r)?;
    let meta = serde_json::json!({
        "representation": "sparse-heightmap",
        "generator_version": GENERATOR_VERSION,
        "dataset_id": dataset_id(spec),
        "spec": spec,
        "contract": contract(k),
        "arrays": {"x": [n, 1, k, k], "y": [n, 1, k, k], "radius": [n]},
        "sources": sources,
    });
    let json = serde_json::to_string_pretty(&meta).unwrap_or_default();
    crate::io::write_atomic(&dir.join("meta.json"), json.as_bytes())?;
    Ok(meta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;

    fn sphere_file(dir: &Path) -> PathBuf {
        let m = shapes::icosphere(1.0, 4);
        let mut obj = String::new();
        for v in &m.vertices {
            obj += &format!("v {} {} {}\n", v.x, v.y, v.z);
        }
        for f in &m.faces {
            obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let path = dir.join("sphere.obj");
        std::fs::write(&path, obj).unwrap();
        path
    }

    #[test]
    fn dense_targets_match_the_sphere_and_the_sparse_maps_agree_with_them() {
        let dir = tempfile::tempdir().unwrap();
        let spec = PairSpec {
            densities: vec![1000, 4000],
            per_cloud: 30,
            radii: vec![4.0, 8.0],
            size: 16,
            seed: 2,
            meshes: vec![sphere_file(dir.path())],
        };
        let (p, infos) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(p.r.len(), 60);
        assert_eq!(infos.len(), 2);
        assert!(infos[0].delta > 1.5 * infos[1].delta, "{infos:?}");
        assert!(p.r.iter().all(|r| *r == 4.0 || *r == 8.0));
        for (row, (xs, ys)) in p.x.chunks(256).zip(p.y.chunks(256)).enumerate() {
            // Every ray within r/2 of the centre hits the sphere (r ≤ 8δ < its radius).
            for (px, v) in ys.iter().enumerate() {
                let (a, b) = ((px % 16) as f32 - 7.5, (px / 16) as f32 - 7.5);
                assert!(a * a + b * b > 16.0 || *v > 0.0, "row {row} misses at {px}");
            }
            // The cap bends away from the tangent plane (of a PCA normal, a little tilted): no
            // pixel is much higher than the centre, the corners are lower.
            let c = ys[8 * 16 + 8];
            assert!(ys.iter().all(|v| *v <= c + 0.05), "row {row}");
            let corners = [0, 15, 240, 255].map(|i| ys[i]);
            assert!(
                corners.iter().all(|v| *v < c),
                "row {row}: {corners:?} vs {c}"
            );
            // Within r/2, where the sparse map is occupied, it agrees with the dense one to a few
            // % of r (the splat, σ = 5r/k, blurs the cap's bend farther out).
            let err = xs
                .iter()
                .zip(ys)
                .enumerate()
                .filter(|(px, _)| {
                    let (a, b) = ((px % 16) as f32 - 7.5, (px / 16) as f32 - 7.5);
                    a * a + b * b <= 16.0
                })
                .map(|(_, xy)| xy)
                .filter(|(x, y)| **x != 0.0 && **y != 0.0)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            assert!(err < 0.1, "row {row}: sparse vs dense {err}");
        }
        let (q, _) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(p.x, q.x);
        assert_eq!(p.y, q.y);
        assert!(dataset_id(&spec).starts_with("up-v1-"));
    }
}
