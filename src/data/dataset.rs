//! Training sets for the sharpness models (thesis §3.1.3.1, §3.2.2, §3.2.3): synthetic shapes
//! and CAD meshes sampled at several densities and noise levels, with exact ground truth, turned
//! into rows of a [`representation`](crate::local::representation) by the same code that inference
//! uses. Written as NPY plus JSON.

use std::path::{Path, PathBuf};

use glam::Vec3;
use rand::seq::index::sample;
use rand::Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::core::cloud::PointCloud;
use crate::core::mesh::{MeshIndex, TriMesh};
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::sampling::{self, SampleMethod};
use crate::core::scan;
use crate::core::seed::{point_rng, run_rng};
use crate::core::spatial::{delta, KdTree};
use crate::data::synth::{self, Shape};
use crate::io::IoError;
use crate::local::representation::{self, Cloud, Kind, Spec};

/// Version of the generator; bump when the contract or the sampling changes.
pub const GENERATOR_VERSION: u32 = 1;

/// The training shapes (the half-pipe is evaluation only and never used).
pub const TRAINING_SHAPES: [Shape; 8] = [
    Shape::Sphere,
    Shape::Cylinder,
    Shape::Cone,
    Shape::Icosahedron,
    Shape::Cubes,
    Shape::Wedge1,
    Shape::Wedge2,
    Shape::Wedge3,
];

/// Settings of a dataset.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetSpec {
    /// Representation of the rows (left out of the JSON for heightmaps, so the ids of
    /// datasets written before the field existed stay the same).
    #[serde(skip_serializing_if = "is_heightmap")]
    pub representation: Kind,
    /// Normal angles: each ring sorted.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub sorted: bool,
    /// Points per sampled cloud.
    pub points: usize,
    /// Heightmaps taken from each cloud.
    pub per_cloud: usize,
    /// Noise levels, σ in δ of the clean samples.
    pub noise: Vec<f32>,
    /// Radius range r, in δ of the (noisy) input, drawn uniformly per heightmap.
    pub radius: (f32, f32),
    /// Side k: image pixels, or rings and spokes.
    pub size: usize,
    /// Run seed.
    pub seed: u64,
    /// CAD meshes added to the synthetic shapes; one with `NAME.curves.ply` beside it takes its
    /// ground truth from those curves, others from dihedral angles over 30°.
    pub meshes: Vec<PathBuf>,
    /// Scanner-like clouds instead of the fixed noise levels (left out of the JSON when unset).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan: Option<ScanSpec>,
    /// Include the synthetic training shapes (left out of the JSON when true).
    #[serde(skip_serializing_if = "is_true")]
    pub synthetic: bool,
}

/// Scanner-like sampling: per source, `clouds` clouds alternating area-uniform and Poisson-disk,
/// each with its own noise σ, density ramp and stray returns.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ScanSpec {
    /// Clouds per source.
    pub clouds: usize,
    /// Range σ is drawn from uniformly per cloud, in δ of the clean samples.
    pub noise: (f32, f32),
    /// Share of points moved 2δ–8δ off the surface.
    pub outliers: f32,
    /// Density ramp depth in [0, 1) (see `sampling::thin_by_density`).
    pub jitter: f32,
    /// Viewpoints of a virtual scan; when > 0, every third cloud of a mesh is one (noise
    /// along the view rays, no density ramp). Left out of the JSON when 0.
    #[serde(skip_serializing_if = "is_zero", default)]
    pub views: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_true(b: &bool) -> bool {
    *b
}

fn is_heightmap(k: &Kind) -> bool {
    *k == Kind::Heightmap
}

impl DatasetSpec {
    /// The representation of the rows.
    pub fn representation(&self) -> Spec {
        Spec {
            kind: self.representation,
            size: self.size,
            sorted: self.sorted,
        }
    }
}

/// One sampled source cloud of the dataset.
#[derive(Debug, Clone, Serialize)]
pub struct SourceInfo {
    /// Shape name or mesh file name.
    pub source: String,
    /// Noise σ in δ.
    pub noise: f32,
    /// Sampling method.
    pub method: String,
    /// δ of the clean samples.
    pub delta_clean: f32,
    /// δ of the noisy cloud (the unit of the radii).
    pub delta_input: f32,
    /// First row of this cloud in the arrays.
    pub first: usize,
    /// Rows from this cloud.
    pub rows: usize,
}

/// The JSON written beside the arrays.
#[derive(Debug, Clone, Serialize)]
pub struct Metadata {
    /// Representation name.
    pub representation: &'static str,
    /// Generator version.
    pub generator_version: u32,
    /// Dataset id: a hash of the spec.
    pub dataset_id: String,
    /// Settings.
    pub spec: DatasetSpec,
    /// Representation contract (copied into the manifest entry of a model trained on it).
    pub contract: serde_json::Value,
    /// Arrays and their shapes.
    pub arrays: serde_json::Value,
    /// Source clouds.
    pub sources: Vec<SourceInfo>,
}

struct Source {
    name: String,
    clean: PointCloud,
    features: Vec<synth::Feature>,
    segments: bool,
    /// View ray of each point of a virtual scan (its noise goes along them).
    rays: Option<Vec<Vec3>>,
}

/// A source before it is sampled: a synthetic shape or a mesh file.
#[derive(Clone, Copy)]
enum SourceRef<'a> {
    Shape(usize, Shape),
    Mesh(usize, &'a Path),
}

fn source_refs(spec: &DatasetSpec) -> Vec<SourceRef<'_>> {
    let shapes = TRAINING_SHAPES
        .iter()
        .enumerate()
        .filter(|_| spec.synthetic)
        .map(|(i, s)| SourceRef::Shape(i, *s));
    let meshes = spec
        .meshes
        .iter()
        .enumerate()
        .map(|(i, p)| SourceRef::Mesh(i, p.as_path()));
    shapes.chain(meshes).collect()
}

/// Samples one source with `n` points by `method` (the clean cloud and its features).
fn load(
    r: SourceRef,
    n: usize,
    method: SampleMethod,
    seed: u64,
    jitter: f32,
    views: usize,
) -> Result<Source, IoError> {
    // A density ramp thins about jitter/2 of the samples; draw more so the count holds.
    let draw = if jitter > 0.0 {
        (n as f32 / (1.0 - jitter.min(0.99) / 2.0)).ceil() as usize
    } else {
        n
    };
    let mut src = match r {
        SourceRef::Shape(i, shape) => {
            let (clean, features) =
                synth::sample_shape_with(shape, draw, seed ^ (i as u64 * 0x9e37), method);
            Source {
                name: format!("{shape:?}").to_lowercase(),
                clean,
                features,
                segments: false,
                rays: None,
            }
        }
        SourceRef::Mesh(i, path) => {
            let (mesh, features, name) = read_part(path)?;
            let s = seed ^ ((100 + i) as u64 * 0x9e37);
            let (clean, rays) = if views > 0 {
                let index = MeshIndex::new(mesh).map_err(|e| IoError::Malformed {
                    path: path.to_path_buf(),
                    message: format!(
                        "{e}; a virtual scan needs a mesh with non-degenerate triangles"
                    ),
                })?;
                let scan = scan::virtual_scan(&index, n, views, s);
                (scan.cloud, Some(scan.rays))
            } else {
                (sampling::sample_mesh(&mesh, draw, s, method), None)
            };
            Source {
                name,
                clean,
                features,
                segments: true,
                rays,
            }
        }
    };
    // A scan has its own density falloff (and its rays would no longer match a thinned cloud).
    if jitter > 0.0 && src.rays.is_none() {
        src.clean = sampling::thin_by_density(&src.clean, jitter, seed);
    }
    Ok(src)
}

/// One cloud to sample: which source, how (a virtual scan from `views` viewpoints when > 0),
/// with which noise, and its index among the source's clouds (it seeds the noise).
struct Plan<'a> {
    source: SourceRef<'a>,
    key: usize,
    method: SampleMethod,
    views: usize,
    noise: f32,
    index: usize,
}

/// The clouds of the dataset in row order. Fixed noise levels keep the order datasets have
/// always had (method, then source, then noise); scan mode goes source by source.
fn plans(spec: &DatasetSpec) -> Vec<Plan<'_>> {
    let refs = source_refs(spec);
    let methods = [SampleMethod::Uniform, SampleMethod::Poisson];
    let mut out = Vec::new();
    match spec.scan {
        None => {
            for method in methods {
                for (key, &source) in refs.iter().enumerate() {
                    for (index, &noise) in spec.noise.iter().enumerate() {
                        out.push(Plan {
                            source,
                            key,
                            method,
                            views: 0,
                            noise,
                            index,
                        });
                    }
                }
            }
        }
        Some(scan) => {
            for (key, &source) in refs.iter().enumerate() {
                for index in 0..scan.clouds {
                    let mut rng = point_rng(spec.seed ^ 0x5ca9, (key * 1024 + index) as u64);
                    let (lo, hi) = scan.noise;
                    let scanned =
                        scan.views > 0 && index % 3 == 2 && matches!(source, SourceRef::Mesh(..));
                    out.push(Plan {
                        source,
                        key,
                        method: methods[index % 2],
                        views: if scanned { scan.views } else { 0 },
                        noise: if hi > lo {
                            rng.random_range(lo..=hi)
                        } else {
                            lo
                        },
                        index,
                    });
                }
            }
        }
    }
    out
}

/// A mesh, its sharp features (the curves beside it, else edges with dihedral angles over 30°)
/// and its file name.
pub fn read_part(path: &Path) -> Result<(TriMesh, Vec<synth::Feature>, String), IoError> {
    let mesh: TriMesh = crate::io::read_mesh(path)?;
    let features = part_features(&mesh, path)?;
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Ok((mesh, features, name))
}

/// The sharp features of the mesh read from `path`: the curves beside it, else its edges with
/// dihedral angles over 30°.
pub fn part_features(mesh: &TriMesh, path: &Path) -> Result<Vec<synth::Feature>, IoError> {
    Ok(match curves_beside(path) {
        Some(curves) => crate::io::read_curves(&curves)?
            .into_iter()
            .map(|[p, q]| synth::Feature::Segment(p, q))
            .collect(),
        None => synth::mesh_features(mesh, synth::DIHEDRAL_DEGREES),
    })
}

/// `NAME.curves.ply` beside the mesh `NAME.EXT` (training/cadgen writes one per part): exact
/// feature curves, used as ground truth instead of the mesh's dihedral edges.
pub fn curves_beside(mesh: &std::path::Path) -> Option<PathBuf> {
    let c = mesh.with_extension("curves.ply");
    c.is_file().then_some(c)
}

/// Rows of one dataset: representations, targets and radii (in δ).
#[derive(Default)]
pub struct Rows {
    /// k·k values per row.
    pub x: Vec<f32>,
    /// Ground-truth sharpness per row.
    pub y: Vec<f32>,
    /// Radius of each row, in δ.
    pub r: Vec<f32>,
}

/// Rows and source record of one cloud.
type CloudRows = (Vec<f32>, Vec<f32>, Vec<f32>, SourceInfo);

/// Builds the dataset in memory. Sources are sampled in parallel; rows keep the plan order, so
/// the result does not depend on the thread count.
pub fn build(spec: &DatasetSpec, progress: &Progress) -> Result<(Rows, Vec<SourceInfo>), IoError> {
    let plans = plans(spec);
    // Plans of one source with one sampling seed run together and share the sample.
    let seed_of = |p: &Plan| {
        spec.seed ^ (p.method as u64 + 1) ^ (p.index as u64 * 0x51ed * spec.scan.is_some() as u64)
    };
    let mut groups: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, p) in plans.iter().enumerate() {
        match groups.last_mut() {
            Some(g)
                if {
                    let q = &plans[g.start];
                    q.key == p.key && seed_of(q) == seed_of(p) && q.views == p.views
                } =>
            {
                g.end = i + 1
            }
            _ => groups.push(i..i + 1),
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let per_group: Vec<Result<Vec<CloudRows>, IoError>> = groups
        .par_iter()
        .map(|g| {
            if progress.is_cancelled() {
                return Ok(Vec::new());
            }
            let first = &plans[g.start];
            let jitter = spec.scan.map_or(0.0, |s| s.jitter);
            let src = load(
                first.source,
                spec.points,
                first.method,
                seed_of(first),
                jitter,
                first.views,
            )?;
            let out = g
                .clone()
                .map(|pi| cloud_rows(spec, &src, &plans[pi], pi))
                .collect();
            let d = done.fetch_add(g.len(), std::sync::atomic::Ordering::Relaxed) + g.len();
            progress.report("dataset: clouds", d as f32 / plans.len().max(1) as f32);
            Ok(out)
        })
        .collect();
    let mut rows = Rows::default();
    let mut infos = Vec::new();
    for g in per_group {
        for (x, y, r, mut info) in g? {
            info.first = rows.y.len();
            rows.x.extend(x);
            rows.y.extend(y);
            rows.r.extend(r);
            infos.push(info);
        }
    }
    Ok((rows, infos))
}

/// The rows of plan `pi` (the `pi`-th cloud of the dataset) from the sampled source `src`.
fn cloud_rows(spec: &DatasetSpec, src: &Source, plan: &Plan, pi: usize) -> CloudRows {
    let repr = spec.representation();
    let outliers = spec.scan.map_or(0.0, |s| s.outliers);
    let mut cloud = src.clean.clone();
    let d_clean = synth::attach_ground_truth(&mut cloud, &src.features, src.segments);
    let gt = cloud
        .attribute_f32("sharpness_gt")
        .map(<[f32]>::to_vec)
        .unwrap_or_default();
    let cseed = spec.seed ^ point_rng(spec.seed, (pi * 31 + plan.index) as u64).random::<u64>();
    match &src.rays {
        Some(rays) => scan::add_ray_noise(&mut cloud, rays, plan.noise * d_clean, cseed),
        None => sampling::add_normal_noise(&mut cloud, plan.noise * d_clean, cseed),
    }
    sampling::add_outliers(&mut cloud, outliers, (2.0 * d_clean, 8.0 * d_clean), cseed);
    // Inference sees noisy points with PCA normals and δ measured on them.
    let tree = KdTree::new(&cloud.positions);
    let nrm = normals::compute(
        &cloud.positions,
        &tree,
        normals::DEFAULT_K,
        &Progress::hidden(),
    );
    let d_in = delta(&cloud.positions, &tree);
    let take = spec.per_cloud.min(cloud.len());
    let mut pick = sample(&mut run_rng(cseed), cloud.len(), take).into_vec();
    pick.sort_unstable();
    let c = Cloud {
        positions: &cloud.positions,
        normals: &nrm,
        tree: &tree,
        delta: d_in,
    };
    let surface = c.surface();
    let mut x = vec![0f32; pick.len() * repr.len()];
    let mut r = vec![0f32; pick.len()];
    x.par_chunks_mut(repr.len().max(1))
        .zip(r.par_iter_mut())
        .zip(pick.par_iter())
        .for_each(|((row, rad), &i)| {
            let mut rng = point_rng(cseed, i as u64);
            *rad = rng.random_range(spec.radius.0..=spec.radius.1);
            let angle = rng.random_range(0.0..std::f32::consts::TAU);
            // A fresh scratch per row: the radial grids cache MLS state between calls.
            let s = &mut representation::Scratch::default();
            representation::build_into(&repr, &c, &surface, i, *rad, angle, cseed, s, row);
        });
    let y = pick.iter().map(|&i| gt[i]).collect();
    let info = SourceInfo {
        source: src.name.clone(),
        noise: plan.noise,
        method: if plan.views > 0 {
            format!("scan-{}", plan.views)
        } else {
            format!("{:?}", plan.method).to_lowercase()
        },
        delta_clean: d_clean,
        delta_input: d_in,
        first: 0,
        rows: pick.len(),
    };
    (x, y, r, info)
}

fn dataset_id(spec: &DatasetSpec) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    serde_json::to_string(spec).unwrap_or_default().hash(&mut h);
    GENERATOR_VERSION.hash(&mut h);
    let prefix = match spec.representation {
        Kind::Heightmap => "hm",
        Kind::NormalAngles => "na",
        Kind::RadialHeightmap => "rh",
    };
    format!("{prefix}-v{GENERATOR_VERSION}-{:016x}", h.finish())
}

/// Builds and writes `x.npy` [n,1,k,k], `y.npy` [n], `radius.npy` [n] and `meta.json` into `dir`.
pub fn write(spec: &DatasetSpec, dir: &Path, progress: &Progress) -> Result<Metadata, IoError> {
    std::fs::create_dir_all(dir).map_err(|source| IoError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let (rows, sources) = build(spec, progress)?;
    let n = rows.y.len();
    let k = spec.size;
    crate::io::write_atomic(
        &dir.join("x.npy"),
        &crate::io::npy::f32_bytes(&[n, 1, k, k], &rows.x),
    )?;
    crate::io::write_atomic(
        &dir.join("y.npy"),
        &crate::io::npy::f32_bytes(&[n], &rows.y),
    )?;
    crate::io::write_atomic(
        &dir.join("radius.npy"),
        &crate::io::npy::f32_bytes(&[n], &rows.r),
    )?;
    let repr = spec.representation();
    let meta = Metadata {
        representation: repr.name(),
        generator_version: GENERATOR_VERSION,
        dataset_id: dataset_id(spec),
        spec: spec.clone(),
        contract: repr.contract(),
        arrays: serde_json::json!({"x": [n, 1, k, k], "y": [n], "radius": [n]}),
        sources,
    };
    let json = serde_json::to_string_pretty(&meta).unwrap_or_default();
    crate::io::write_atomic(&dir.join("meta.json"), json.as_bytes())?;
    Ok(meta)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_dataset_is_deterministic_and_labelled() {
        let spec = DatasetSpec {
            representation: Kind::Heightmap,
            sorted: false,
            points: 3000,
            per_cloud: 50,
            noise: vec![0.0, 1.5],
            radius: (2.0, 9.0),
            size: 32,
            seed: 3,
            meshes: vec![],
            scan: None,
            synthetic: true,
        };
        let (a, infos) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(a.y.len(), 8 * 2 * 2 * 50);
        assert_eq!(a.x.len(), a.y.len() * 32 * 32);
        assert_eq!(infos.len(), 32);
        assert!(a.r.iter().all(|r| (2.0..=9.0).contains(r)));
        assert!(a.y.iter().all(|s| (0.0..=1.0).contains(s)));
        assert!(a.y.iter().any(|s| *s > 0.5), "some rows near features");
        // Sphere rows carry no sharpness.
        assert!(a.y[..100].iter().all(|s| *s == 0.0));
        let (b, _) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(a.x, b.x);
        assert_eq!(a.y, b.y);
    }

    #[test]
    fn a_sorted_normal_angles_dataset_holds_sorted_rings_of_angles() {
        let spec = DatasetSpec {
            representation: Kind::NormalAngles,
            sorted: true,
            points: 2000,
            per_cloud: 20,
            noise: vec![0.0],
            radius: (3.0, 6.0),
            size: 12,
            seed: 5,
            meshes: vec![],
            scan: None,
            synthetic: true,
        };
        let (a, _) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(a.x.len(), a.y.len() * 144);
        assert!(a.x.iter().all(|v| (0.0..=std::f32::consts::PI).contains(v)));
        assert!(a.x.chunks(12).all(|r| r.windows(2).all(|w| w[0] <= w[1])));
        // Rows near features see bent normals, rows on the sphere hardly any.
        let mean = |pick: &dyn Fn(f32) -> bool| {
            let rows: Vec<&[f32]> =
                a.x.chunks(144)
                    .zip(&a.y)
                    .filter(|(_, y)| pick(**y))
                    .map(|(r, _)| r)
                    .collect();
            rows.iter()
                .map(|r| r.iter().sum::<f32>() / 144.0)
                .sum::<f32>()
                / rows.len() as f32
        };
        let (sharp, flat) = (mean(&|y| y > 0.7), mean(&|y| y == 0.0));
        assert!(
            sharp > 3.0 * flat,
            "sharp rows {sharp} rad, flat rows {flat} rad"
        );
        assert_ne!(
            dataset_id(&spec),
            dataset_id(&DatasetSpec {
                sorted: false,
                ..spec.clone()
            })
        );
        assert!(dataset_id(&spec).starts_with("na-v"));
    }

    #[test]
    fn scan_mode_draws_each_clouds_noise_in_range_and_is_deterministic() {
        let spec = DatasetSpec {
            representation: Kind::Heightmap,
            sorted: false,
            points: 2000,
            per_cloud: 20,
            noise: vec![],
            radius: (4.0, 8.0),
            size: 16,
            seed: 7,
            meshes: vec![],
            scan: Some(ScanSpec {
                clouds: 3,
                noise: (0.5, 2.5),
                outliers: 0.02,
                jitter: 0.5,
                views: 0,
            }),
            synthetic: true,
        };
        let (a, infos) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(infos.len(), 8 * 3);
        assert_eq!(a.y.len(), 8 * 3 * 20);
        assert!(infos.iter().all(|i| (0.5..=2.5).contains(&i.noise)));
        // Each cloud draws its own σ and alternates the sampling method.
        assert!(infos.windows(2).any(|w| w[0].noise != w[1].noise));
        assert_eq!(infos[0].method, "uniform");
        assert_eq!(infos[1].method, "poisson");
        let (b, _) = build(&spec, &Progress::hidden()).unwrap();
        assert_eq!(a.x, b.x);
        // The scan settings are part of the id; the defaults leave old ids alone.
        assert_ne!(
            dataset_id(&spec),
            dataset_id(&DatasetSpec {
                scan: None,
                ..spec.clone()
            })
        );
        let legacy = serde_json::to_string(&DatasetSpec {
            scan: None,
            ..spec.clone()
        })
        .unwrap();
        assert!(!legacy.contains("scan") && !legacy.contains("synthetic"));
    }

    #[test]
    fn every_third_cloud_of_a_mesh_is_a_virtual_scan_with_truth_from_the_curves() {
        let dir = tempfile::tempdir().unwrap();
        let m = crate::core::shapes::cube(1.0);
        let mut obj = String::new();
        for v in &m.vertices {
            obj += &format!("v {} {} {}\n", v.x, v.y, v.z);
        }
        for f in &m.faces {
            obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let path = dir.path().join("cube.obj");
        std::fs::write(&path, obj).unwrap();
        let spec = DatasetSpec {
            representation: Kind::Heightmap,
            sorted: false,
            points: 3000,
            per_cloud: 200,
            noise: vec![],
            radius: (4.0, 8.0),
            size: 16,
            seed: 3,
            meshes: vec![path],
            scan: Some(ScanSpec {
                clouds: 3,
                noise: (0.0, 0.0),
                outliers: 0.0,
                jitter: 0.0,
                views: 4,
            }),
            synthetic: false,
        };
        let (rows, infos) = build(&spec, &Progress::hidden()).unwrap();
        let methods: Vec<&str> = infos.iter().map(|i| i.method.as_str()).collect();
        assert_eq!(methods, ["uniform", "poisson", "scan-4"]);
        // The cube's edges (dihedral 90°) are sharp in the scan as in the samples.
        let scan = &rows.y[infos[2].first..infos[2].first + infos[2].rows];
        let sharp = scan.iter().filter(|&&y| y >= 0.75).count();
        assert!(
            sharp > 5 && sharp < scan.len() / 2,
            "{sharp} of {}",
            scan.len()
        );
        let json = serde_json::to_string(&spec).unwrap();
        assert!(json.contains("\"views\":4"));
    }
}
