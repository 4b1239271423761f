//! `crease dataset`: training tensors (NPY) plus meta.json.

use std::path::PathBuf;

use super::args::check_counts;
use super::CliError;
use crate::core::progress::Progress;
use crate::data::dataset::{self, DatasetSpec, ScanSpec};
use crate::data::upsample_pairs;
use crate::local::representation::{Kind as Representation, Spec};

/// Dataset purposes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DatasetKind {
    /// Sharpness-field models (§3.1-3.2).
    Sharpness,
    /// Super-resolution models (§5.2): sparse and dense heightmap pairs from meshes only.
    Upsample,
}

/// Arguments of `crease dataset`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What the dataset is for.
    #[arg(value_enum)]
    kind: DatasetKind,
    /// Output folder.
    #[arg(short, long)]
    output: PathBuf,
    /// Neighbourhood representation.
    #[arg(long, value_enum, default_value_t = Representation::Heightmap)]
    representation: Representation,
    /// Normal angles: sort each ring ascending (rotation invariant, §3.1.4).
    #[arg(long)]
    sorted: bool,
    /// Points per sampled cloud.
    #[arg(long, default_value_t = 20_000)]
    points: usize,
    /// Rows taken from each cloud.
    #[arg(long, default_value_t = 1_000)]
    per_cloud: usize,
    /// Noise levels, σ in δ, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1.5,3")]
    noise: Vec<f32>,
    /// Smallest neighbourhood radius, in δ.
    #[arg(long, default_value_t = 2.0)]
    radius_min: f32,
    /// Largest neighbourhood radius, in δ.
    #[arg(long, default_value_t = 9.0)]
    radius_max: f32,
    /// Side: heightmap pixels (default 64), or radial-grid rings and spokes (default 30).
    #[arg(long)]
    size: Option<usize>,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// CAD meshes to add to the synthetic shapes (ground truth from `NAME.curves.ply` beside the
    /// mesh when there is one, as training/cadgen writes them; else from dihedral angles).
    #[arg(long)]
    mesh: Vec<PathBuf>,
    /// Also every `.obj` mesh in this folder, in name order (a training/cadgen split).
    #[arg(long, value_name = "DIR")]
    mesh_dir: Vec<PathBuf>,
    /// Scanner-like clouds: σ drawn per cloud from LO..HI (in δ of the clean samples) instead
    /// of the `--noise` levels.
    #[arg(long, value_name = "LO,HI", value_delimiter = ',')]
    noise_range: Option<Vec<f32>>,
    /// Scan mode: clouds per source, alternating area-uniform and Poisson-disk.
    #[arg(long, default_value_t = 2, requires = "noise_range")]
    clouds: usize,
    /// Scan mode: share of points moved 2δ–8δ off the surface (stray returns).
    #[arg(long, default_value_t = 0.0, requires = "noise_range")]
    outliers: f32,
    /// Scan mode: depth of a smooth density ramp over each part, in [0, 1).
    #[arg(long, default_value_t = 0.0, requires = "noise_range")]
    jitter: f32,
    /// Scan mode: every third cloud of a mesh is a virtual scan from this many viewpoints
    /// (first hits of rays, noise along the rays); 0 = none.
    #[arg(long, default_value_t = 0, requires = "noise_range")]
    scan_views: usize,
    /// Leave out the synthetic training shapes (meshes only).
    #[arg(long)]
    no_synthetic: bool,
    /// Upsample: Poisson-disk sample sizes per mesh, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "625,1250,2500,5000,10000,20000"
    )]
    densities: Vec<usize>,
    /// Upsample: heightmap radii in δ, one drawn per pair, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "4,8")]
    radii: Vec<f32>,
}

/// The `--mesh` files, then each `--mesh-dir`'s `.obj` files in name order.
fn meshes(a: &Args) -> Result<Vec<PathBuf>, CliError> {
    let mut out = a.mesh.clone();
    for dir in &a.mesh_dir {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| CliError::Usage(format!("--mesh-dir {}: {e}", dir.display())))?;
        let mut found: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "obj"))
            .collect();
        if found.is_empty() {
            return Err(CliError::Usage(format!(
                "--mesh-dir {} holds no .obj meshes",
                dir.display()
            )));
        }
        found.sort();
        out.extend(found);
    }
    Ok(out)
}

/// Checks the settings and writes the dataset.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    if a.kind == DatasetKind::Upsample {
        return upsample(a, progress);
    }
    let (rmin, rmax) = (a.radius_min, a.radius_max);
    if !(rmin > 0.0 && rmin <= rmax && rmax <= 50.0) {
        return Err(CliError::Usage(format!(
            "--radius-min {rmin} --radius-max {rmax}: use 0 < min <= max <= 50 (in δ)"
        )));
    }
    let size = a.size.unwrap_or(Spec::new(a.representation).size);
    if !(8..=256).contains(&size) {
        return Err(CliError::Usage(format!("--size {size}: use 8 to 256")));
    }
    if a.sorted && a.representation != Representation::NormalAngles {
        return Err(CliError::Usage(
            "--sorted applies to --representation normal-angles only".into(),
        ));
    }
    let scan = match &a.noise_range {
        None => None,
        Some(r) => {
            let [lo, hi] = r[..] else {
                return Err(CliError::Usage(format!(
                    "--noise-range takes two values LO,HI (got {r:?}), e.g. --noise-range 0,3"
                )));
            };
            if !(0.0 <= lo && lo <= hi && hi <= 10.0) {
                return Err(CliError::Usage(format!(
                    "--noise-range {lo},{hi}: use 0 <= LO <= HI <= 10 (in δ)"
                )));
            }
            if a.clouds == 0
                || a.scan_views > 64
                || !(0.0..=0.5).contains(&a.outliers)
                || !(0.0..1.0).contains(&a.jitter)
            {
                return Err(CliError::Usage(format!(
                    "--clouds {} --outliers {} --jitter {} --scan-views {}: use clouds >= 1, outliers in [0, 0.5], jitter in [0, 1), scan views <= 64",
                    a.clouds, a.outliers, a.jitter, a.scan_views
                )));
            }
            Some(ScanSpec {
                clouds: a.clouds,
                noise: (lo, hi),
                outliers: a.outliers,
                jitter: a.jitter,
                views: a.scan_views,
            })
        }
    };
    let top = scan.map_or_else(
        || a.noise.iter().copied().fold(0.0, f32::max),
        |s| s.noise.1,
    );
    check_counts(a.points, top)?;
    let meshes = meshes(&a)?;
    if a.no_synthetic && meshes.is_empty() {
        return Err(CliError::Usage(
            "--no-synthetic leaves no sources: add --mesh or --mesh-dir".into(),
        ));
    }
    let spec = DatasetSpec {
        representation: a.representation,
        sorted: a.sorted,
        points: a.points,
        per_cloud: a.per_cloud,
        noise: a.noise,
        radius: (rmin, rmax),
        size,
        seed: a.seed,
        meshes,
        scan,
        synthetic: !a.no_synthetic,
    };
    let meta = dataset::write(&spec, &a.output, progress)?;
    println!(
        "{}: {} rows from {} clouds (dataset {})",
        a.output.display(),
        meta.arrays["y"][0],
        meta.sources.len(),
        meta.dataset_id
    );
    Ok(())
}

/// `crease dataset upsample`: paired sparse and dense heightmaps from the meshes.
fn upsample(a: Args, progress: &Progress) -> Result<(), CliError> {
    let size = a.size.unwrap_or(32);
    if !(8..=256).contains(&size) {
        return Err(CliError::Usage(format!("--size {size}: use 8 to 256")));
    }
    if a.densities.is_empty() || a.densities.iter().any(|n| !(50..=10_000_000).contains(n)) {
        return Err(CliError::Usage(format!(
            "--densities {:?}: give one or more sample sizes from 50 to 10,000,000",
            a.densities
        )));
    }
    if a.radii.is_empty() || a.radii.iter().any(|r| !(*r > 0.0 && *r <= 50.0)) {
        return Err(CliError::Usage(format!(
            "--radii {:?}: give one or more radii in (0, 50] δ",
            a.radii
        )));
    }
    let meshes = meshes(&a)?;
    if meshes.is_empty() {
        return Err(CliError::Usage(
            "dataset upsample needs meshes: add --mesh or --mesh-dir".into(),
        ));
    }
    let spec = upsample_pairs::PairSpec {
        densities: a.densities,
        per_cloud: a.per_cloud,
        radii: a.radii,
        size,
        seed: a.seed,
        meshes,
    };
    let meta = upsample_pairs::write(&spec, &a.output, progress)?;
    println!(
        "{}: {} pairs from {} clouds (dataset {})",
        a.output.display(),
        meta["arrays"]["radius"][0],
        meta["sources"].as_array().map_or(0, Vec::len),
        meta["dataset_id"].as_str().unwrap_or("")
    );
    Ok(())
}
