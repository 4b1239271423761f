//! The `crease` command line: argument parsing and one function per subcommand.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use serde_json::json;
use thiserror::Error;

use crate::cloud::NonFinitePolicy;
use crate::eval;
use crate::io::{self, BinLayout, IoError, ReadOptions, WriteOptions};
use crate::mesh::{MeshError, MeshIndex};
use crate::pipeline::{self, PipelineError};
use crate::progress::Progress;
use crate::sampling::{self, SampleMethod};
use crate::spatial::{delta, KdTree};

/// Errors reported by the CLI, each mapped to an exit code.
#[derive(Debug, Error)]
pub enum CliError {
    /// Bad input file.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Bad reference mesh.
    #[error("{path}: {source}")]
    Mesh { path: PathBuf, source: MeshError },
    /// Bad arguments.
    #[error("{0}")]
    Usage(String),
    /// A stage failed.
    #[error(transparent)]
    Stage(#[from] PipelineError),
    /// The service failed.
    #[error("{0}")]
    Service(String),
    /// A submission did not succeed.
    #[error(transparent)]
    Submit(#[from] crate::submit::SubmitError),
}

impl CliError {
    /// Exit code: 2 for bad input or usage, 1 for failures inside a stage.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Stage(_) | CliError::Service(_) => 1,
            CliError::Submit(e) => e.exit_code(),
            _ => 2,
        }
    }
}

/// Fine-feature recovery for scanned point clouds.
#[derive(Debug, Parser)]
#[command(name = "crease", version, about)]
pub struct Cli {
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

/// Options for reading input clouds.
#[derive(Debug, Args, Clone)]
pub struct InputArgs {
    /// Record layout of .bin input.
    #[arg(long, value_enum, default_value_t = BinLayout::Xyz)]
    pub layout: BinLayout,
    /// Drop points with NaN/inf coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
}

impl InputArgs {
    fn read_options(&self) -> ReadOptions {
        ReadOptions {
            layout: self.layout,
            non_finite: if self.drop_non_finite {
                NonFinitePolicy::Drop
            } else {
                NonFinitePolicy::Error
            },
        }
    }
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print point count, attributes, bounding box and δ.
    Info {
        /// Input cloud (.ply, .bin, .xyz) or mesh.
        input: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Convert between cloud formats (chosen by extension).
    Convert {
        /// Input cloud.
        input: PathBuf,
        /// Output cloud.
        output: PathBuf,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
        /// Record layout of .bin output (default: the input layout).
        #[arg(long, value_enum)]
        out_layout: Option<BinLayout>,
    },
    /// Compute oriented PCA normals.
    Normals {
        /// Input cloud.
        input: PathBuf,
        /// Output cloud.
        #[arg(short, long)]
        output: PathBuf,
        /// Neighbours per normal.
        #[arg(long, default_value_t = crate::normals::DEFAULT_K)]
        k: usize,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Sample points with normals on a mesh.
    Sample {
        /// Input mesh (.obj, .off, .stl, .ply with faces).
        mesh: PathBuf,
        /// Output cloud.
        #[arg(short, long)]
        output: PathBuf,
        /// Number of points.
        #[arg(long)]
        points: usize,
        #[command(flatten)]
        sample: SampleArgs,
        /// Add `sharpness_gt` from the mesh edges with a dihedral angle over 30°.
        #[arg(long)]
        sharpness_gt: bool,
    },
    /// Compute the sharpness field with a CNN model.
    Sharpness {
        /// Input cloud.
        input: PathBuf,
        /// Output cloud (adds `sharpness`).
        #[arg(short, long)]
        output: PathBuf,
        /// Model name from models/manifest.json.
        #[arg(long, default_value = crate::sharpness::DEFAULT_MODEL)]
        model: String,
        /// Heightmap radius in δ.
        #[arg(long, default_value_t = crate::sharpness::DEFAULT_RADIUS)]
        radius: f32,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Feature-aware smoothing that keeps sharp edges and places points on them (§3.3).
    Smooth {
        /// Input cloud (uses its `sharpness` if present, else computes it).
        input: PathBuf,
        /// Output cloud: input points in input order, then points placed on edges (edge = 1).
        #[arg(short, long)]
        output: PathBuf,
        /// Smoothing radius R in δ.
        #[arg(long, default_value_t = crate::smooth::DEFAULT_RADIUS)]
        radius: f32,
        /// Sharpness model, used when the input has no `sharpness`.
        #[arg(long, default_value = crate::sharpness::DEFAULT_MODEL)]
        model: String,
        /// How neighbours across edges are excluded.
        #[arg(long, value_enum, default_value_t = crate::smooth::Method::Kernel)]
        method: crate::smooth::Method,
        /// Smoothing passes.
        #[arg(long, default_value_t = crate::smooth::DEFAULT_ITERATIONS)]
        iterations: usize,
        /// Surface fitted to each point's weighted neighbours.
        #[arg(long, value_enum, default_value_t = crate::smooth::Fit::Sphere)]
        fit: crate::smooth::Fit,
        /// Rings and spokes of the kernel's radial grid (4 to 64).
        #[arg(long, default_value_t = crate::smooth::KERNEL_GRID)]
        grid: usize,
        /// Barrier sharpness s_min.
        #[arg(long, default_value_t = crate::smooth::S_MIN)]
        s_min: f32,
        /// Do not add points on the edges.
        #[arg(long)]
        no_edge_points: bool,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Segment the surface into smooth patches (adds `patch`, §3.3.3).
    Segment {
        /// Input cloud (uses its `sharpness` if present, else computes it).
        input: PathBuf,
        /// Output cloud.
        #[arg(short, long)]
        output: PathBuf,
        /// Joining rule.
        #[arg(long, value_enum, default_value_t = crate::segment::SegmentMethod::Weights)]
        method: crate::segment::SegmentMethod,
        /// Flood-fill radius in δ.
        #[arg(long, default_value_t = 4.0)]
        radius: f32,
        /// Patches with fewer points are merged into their neighbours.
        #[arg(long, default_value_t = 30)]
        min_patch: usize,
        /// Sharpness model, used when the input has no `sharpness`.
        #[arg(long, default_value = crate::sharpness::DEFAULT_MODEL)]
        model: String,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Extract the edge graph of sharp features (§3.3.4): PLY (vertex + edge) or OBJ (`l`).
    Edges {
        /// Input cloud (uses its `sharpness` if present, else computes it).
        input: PathBuf,
        /// Output graph: .ply or .obj.
        #[arg(short, long)]
        output: PathBuf,
        /// Step length r_n in δ.
        #[arg(long, default_value_t = 3.0)]
        step: f32,
        /// Sharpness threshold for edge points.
        #[arg(long, default_value_t = 0.35)]
        threshold: f32,
        /// Sharpness model, used when the input has no `sharpness`.
        #[arg(long, default_value = crate::sharpness::DEFAULT_MODEL)]
        model: String,
        /// Write ASCII PLY.
        #[arg(long)]
        ascii: bool,
        #[command(flatten)]
        read: InputArgs,
    },
    /// Generate a training or evaluation shape with exact ground-truth sharpness.
    Synth {
        /// Shape to generate.
        #[arg(value_enum)]
        shape: crate::synth::Shape,
        /// Output cloud.
        #[arg(short, long)]
        output: PathBuf,
        /// Number of points.
        #[arg(long, default_value_t = 20_000)]
        points: usize,
        #[command(flatten)]
        sample: SampleArgs,
    },
    /// Write a training dataset (NPY tensors plus meta.json).
    Dataset {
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
        /// CAD meshes to add to the synthetic shapes (ground truth from dihedral angles).
        #[arg(long)]
        mesh: Vec<PathBuf>,
    },
    /// Run the HTTP job service.
    Serve(ServeArgs),
    /// Submit a cloud to a running service, follow its progress, download the result.
    Submit {
        /// Input cloud (.ply, .bin, .xyz).
        input: PathBuf,
        /// Service base URL.
        #[arg(long, env = "CREASE_SERVER")]
        server: String,
        /// Stage names separated by commas (e.g. normals,project) or a JSON job spec file.
        #[arg(long)]
        pipeline: String,
        /// Where to write the result (.ply, .bin, .xyz).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Bearer token.
        #[arg(long, env = "CREASE_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Record layout of a .bin input.
        #[arg(long, value_enum, default_value_t = BinLayout::Xyz)]
        layout: BinLayout,
        /// Idempotency key; a retry with the same key reuses the job.
        #[arg(long)]
        idempotency_key: Option<String>,
    },
    /// Write the service's OpenAPI document (regenerates openapi/openapi.json).
    Openapi {
        /// Output file; stdout if absent.
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Exit 0 if GET URL answers 2xx (container health checks).
    Probe {
        /// URL to fetch.
        url: String,
    },
    /// D2M, Hausdorff and Chamfer distance against a reference mesh (§6.2).
    Eval {
        /// Points (cloud) or mesh to evaluate.
        points: PathBuf,
        /// Reference mesh.
        #[arg(long)]
        reference: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Seed for subsampling and surface samples.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        read: InputArgs,
    },
}

/// Options shared by the commands that sample surfaces.
#[derive(Debug, Args, Clone)]
pub struct SampleArgs {
    /// Gaussian noise along the normals, sigma in δ of the clean samples.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f32,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampling method.
    #[arg(long, value_enum, default_value_t = SampleMethod::Uniform)]
    pub method: SampleMethod,
    /// Write ASCII PLY.
    #[arg(long)]
    pub ascii: bool,
}

/// Adds noise of `a.noise`·`delta` along the normals, then writes `cloud` to `output`.
fn write_sampled(
    mut cloud: crate::cloud::PointCloud,
    delta: f32,
    a: &SampleArgs,
    output: &std::path::Path,
) -> Result<(), CliError> {
    if a.noise > 0.0 {
        sampling::add_normal_noise(&mut cloud, a.noise * delta, a.seed);
    }
    io::write_cloud(
        output,
        &cloud,
        &WriteOptions {
            ascii: a.ascii,
            ..Default::default()
        },
    )?;
    Ok(())
}

/// Writes `cloud` to `output` (binary PLY unless `ascii`).
fn write_plain(
    output: &std::path::Path,
    cloud: &crate::cloud::PointCloud,
    ascii: bool,
) -> Result<(), CliError> {
    io::write_cloud(
        output,
        cloud,
        &WriteOptions {
            ascii,
            ..Default::default()
        },
    )?;
    Ok(())
}

/// Dataset purposes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DatasetKind {
    /// Sharpness-field models (§3.1-3.2).
    Sharpness,
}

/// Neighbourhood representations a dataset can hold.
pub use crate::representation::Kind as Representation;

/// Settings of `crease serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Listen address (port 0 picks a free port; the chosen one is printed).
    #[arg(long, default_value = "127.0.0.1:8080", env = "CREASE_ADDR")]
    pub addr: std::net::SocketAddr,
    /// Folder for the job database, inputs and results.
    #[arg(long, default_value = "crease-data", env = "CREASE_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Concurrent jobs (default: cores; 0 accepts jobs without running them).
    #[arg(long, env = "CREASE_WORKERS")]
    pub workers: Option<usize>,
    /// Queued jobs beyond which uploads get 429.
    #[arg(long, default_value_t = 64, env = "CREASE_QUEUE_CAPACITY")]
    pub queue_capacity: usize,
    /// Largest upload, bytes.
    #[arg(long, default_value_t = 1 << 30, env = "CREASE_MAX_UPLOAD_BYTES")]
    pub max_upload_bytes: u64,
    /// Largest cloud, points.
    #[arg(long, default_value_t = 20_000_000, env = "CREASE_MAX_POINTS")]
    pub max_points: usize,
    /// Wall-time limit per job, seconds.
    #[arg(long, default_value_t = 3600, env = "CREASE_JOB_TIMEOUT")]
    pub job_timeout: u64,
    /// How long ended jobs and results are kept, seconds.
    #[arg(long, default_value_t = 86_400, env = "CREASE_RESULT_TTL")]
    pub result_ttl: u64,
    /// Limit on non-streaming requests (uploads included), seconds.
    #[arg(long, default_value_t = 600, env = "CREASE_REQUEST_TIMEOUT")]
    pub request_timeout: u64,
    /// File with one bearer token per line; enables auth.
    #[arg(long, env = "CREASE_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Also require a token for /healthz and /readyz.
    #[arg(long)]
    pub auth_health: bool,
    /// Also require a token for /metrics.
    #[arg(long)]
    pub auth_metrics: bool,
}

fn serve_config(a: ServeArgs) -> Result<crate::service::Config, CliError> {
    let mut tokens: Vec<String> = std::env::var("CREASE_TOKENS")
        .unwrap_or_default()
        .split(',')
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
        .collect();
    if let Some(f) = &a.token_file {
        let text = std::fs::read_to_string(f)
            .map_err(|e| CliError::Usage(format!("token file {}: {e}", f.display())))?;
        let before = tokens.len();
        tokens.extend(
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(String::from),
        );
        if tokens.len() == before {
            return Err(CliError::Usage(format!(
                "token file {} holds no tokens",
                f.display()
            )));
        }
    }
    let secs = std::time::Duration::from_secs;
    Ok(crate::service::Config {
        addr: a.addr,
        data_dir: a.data_dir,
        workers: a
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        queue_capacity: a.queue_capacity,
        max_upload_bytes: a.max_upload_bytes,
        max_points: a.max_points,
        job_timeout: secs(a.job_timeout.max(1)),
        result_ttl: secs(a.result_ttl),
        request_timeout: secs(a.request_timeout.max(1)),
        tokens,
        auth_health: a.auth_health,
        auth_metrics: a.auth_metrics,
    })
}

fn check_counts(points: usize, noise: f32) -> Result<(), CliError> {
    if points == 0 || points > 100_000_000 {
        return Err(CliError::Usage(format!(
            "--points {points}: use 1 to 100000000"
        )));
    }
    if !(0.0..=100.0).contains(&noise) {
        return Err(CliError::Usage(format!(
            "--noise {noise}: use 0 to 100 (in δ)"
        )));
    }
    Ok(())
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    if let Some(t) = cli.threads {
        if t == 0 {
            return Err(CliError::Usage("--threads must be at least 1".into()));
        }
        // Fails only if a pool already exists, in which case that pool is used.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    let progress = Progress::terminal();
    match cli.command {
        Command::Info { input, json, read } => {
            let cloud = io::read_cloud(&input, &read.read_options())?;
            let tree = KdTree::new(&cloud.positions);
            let d = delta(&cloud.positions, &tree);
            let (lo, hi) = cloud.bbox().unwrap_or_default();
            let mut attrs: Vec<String> = Vec::new();
            if cloud.normals.is_some() {
                attrs.extend(["nx", "ny", "nz"].map(String::from));
            }
            attrs.extend(cloud.attributes.iter().map(|a| a.name.clone()));
            if json {
                let v = json!({
                    "points": cloud.len(),
                    "attributes": attrs,
                    "normals": cloud.normals.is_some(),
                    "bbox": {"min": lo.to_array(), "max": hi.to_array()},
                    "delta": d,
                });
                println!("{v}");
            } else {
                println!("file:       {}", input.display());
                println!("points:     {}", cloud.len());
                println!(
                    "attributes: {}",
                    if attrs.is_empty() {
                        "(none)".into()
                    } else {
                        attrs.join(" ")
                    }
                );
                println!("bbox:       {:?} .. {:?}", lo.to_array(), hi.to_array());
                println!("delta:      {d}");
            }
        }
        Command::Convert {
            input,
            output,
            ascii,
            read,
            out_layout,
        } => {
            let cloud = io::read_cloud(&input, &read.read_options())?;
            let opts = WriteOptions {
                ascii,
                layout: out_layout.unwrap_or(read.layout),
            };
            io::write_cloud(&output, &cloud, &opts)?;
        }
        Command::Normals {
            input,
            output,
            k,
            ascii,
            read,
        } => {
            let mut cloud = io::read_cloud(&input, &read.read_options())?;
            pipeline::compute_normals(&mut cloud, k, &progress)?;
            write_plain(&output, &cloud, ascii)?;
        }
        Command::Synth {
            shape,
            output,
            points,
            sample,
        } => {
            check_counts(points, sample.noise)?;
            let (mut cloud, features) =
                crate::synth::sample_shape_with(shape, points, sample.seed, sample.method);
            let d = crate::synth::attach_ground_truth(&mut cloud, &features, false);
            write_sampled(cloud, d, &sample, &output)?;
        }
        Command::Sample {
            mesh,
            output,
            points,
            sample,
            sharpness_gt,
        } => {
            check_counts(points, sample.noise)?;
            let m = io::read_mesh(&mesh)?;
            let mut cloud = sampling::sample_mesh(&m, points, sample.seed, sample.method);
            let d = if sharpness_gt {
                let features = crate::synth::mesh_features(&m, crate::synth::DIHEDRAL_DEGREES);
                crate::synth::attach_ground_truth(&mut cloud, &features, true)
            } else {
                delta(&cloud.positions, &KdTree::new(&cloud.positions))
            };
            write_sampled(cloud, d, &sample, &output)?;
        }
        Command::Dataset {
            kind: DatasetKind::Sharpness,
            output,
            representation,
            sorted,
            points,
            per_cloud,
            noise,
            radius_min,
            radius_max,
            size,
            seed,
            mesh,
        } => {
            if !(radius_min > 0.0 && radius_min <= radius_max && radius_max <= 50.0) {
                return Err(CliError::Usage(format!("--radius-min {radius_min} --radius-max {radius_max}: use 0 < min <= max <= 50 (in δ)")));
            }
            let size = size.unwrap_or(crate::representation::Spec::new(representation).size);
            if !(8..=256).contains(&size) {
                return Err(CliError::Usage(format!("--size {size}: use 8 to 256")));
            }
            if sorted && representation != Representation::NormalAngles {
                return Err(CliError::Usage(
                    "--sorted applies to --representation normal-angles only".into(),
                ));
            }
            check_counts(points, noise.iter().copied().fold(0.0, f32::max))?;
            let spec = crate::dataset::DatasetSpec {
                representation,
                sorted,
                points,
                per_cloud,
                noise,
                radius: (radius_min, radius_max),
                size,
                seed,
                meshes: mesh,
            };
            let meta = crate::dataset::write(&spec, &output, &progress)?;
            println!(
                "{}: {} rows from {} clouds (dataset {})",
                output.display(),
                meta.arrays["y"][0],
                meta.sources.len(),
                meta.dataset_id
            );
        }
        Command::Sharpness {
            input,
            output,
            model,
            radius,
            ascii,
            read,
        } => {
            let mut cloud = io::read_cloud(&input, &read.read_options())?;
            pipeline::run(
                &mut cloud,
                &[pipeline::Stage::Sharpness { model, radius }],
                &progress,
            )?;
            write_plain(&output, &cloud, ascii)?;
        }
        Command::Smooth {
            input,
            output,
            radius,
            model,
            method,
            iterations,
            fit,
            grid,
            s_min,
            no_edge_points,
            ascii,
            read,
        } => {
            if !(0.0..=1.0).contains(&s_min) {
                return Err(CliError::Usage(format!("--s-min {s_min}: use 0 to 1")));
            }
            let mut cloud = io::read_cloud(&input, &read.read_options())?;
            pipeline::ensure_sharpness(&mut cloud, &model, "smooth", &progress)?;
            let p = crate::smooth::Params {
                radius,
                s_min,
                iterations,
                method,
                place_edges: !no_edge_points,
                fit,
                grid,
            };
            pipeline::smooth_cloud(&mut cloud, &p, &progress)?;
            write_plain(&output, &cloud, ascii)?;
        }
        Command::Segment {
            input,
            output,
            method,
            radius,
            min_patch,
            model,
            ascii,
            read,
        } => {
            if !(radius > 0.0 && radius <= 50.0) {
                return Err(CliError::Usage(format!("--radius {radius}: use (0, 50] δ")));
            }
            let mut cloud = io::read_cloud(&input, &read.read_options())?;
            pipeline::ensure_sharpness(&mut cloud, &model, "segment", &progress)?;
            let p = crate::segment::SegmentParams {
                radius,
                min_patch,
                method,
                ..Default::default()
            };
            pipeline::segment_cloud(&mut cloud, &p, &progress)?;
            write_plain(&output, &cloud, ascii)?;
        }
        Command::Edges {
            input,
            output,
            step,
            threshold,
            model,
            ascii,
            read,
        } => {
            if !(step > 0.0 && step <= 20.0) {
                return Err(CliError::Usage(format!("--step {step}: use (0, 20] δ")));
            }
            if !(threshold > 0.0 && threshold < 1.0) {
                return Err(CliError::Usage(format!(
                    "--threshold {threshold}: use (0, 1)"
                )));
            }
            let ext = output
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if !matches!(ext.as_deref(), Some("ply" | "obj")) {
                return Err(CliError::Usage(format!(
                    "{}: the edge graph is written as .ply or .obj",
                    output.display()
                )));
            }
            let mut cloud = io::read_cloud(&input, &read.read_options())?;
            pipeline::ensure_sharpness(&mut cloud, &model, "edges", &progress)?;
            let p = crate::edges::EdgeParams {
                step,
                threshold,
                ..Default::default()
            };
            let g = pipeline::edge_graph(&mut cloud, &p, &progress)?;
            let bytes = if ext.as_deref() == Some("obj") {
                g.to_obj().into_bytes()
            } else {
                g.to_ply(ascii)
            };
            io::write_atomic(&output, &bytes)?;
            eprintln!(
                "{}: {} vertices ({} corners), {} segments, {} graph edges",
                output.display(),
                g.points.len(),
                g.corner.iter().filter(|&&c| c).count(),
                g.edges.len(),
                g.chains().len()
            );
        }
        Command::Serve(a) => {
            let config = serve_config(a)?;
            let _ = tracing_subscriber::fmt()
                .with_env_filter(
                    tracing_subscriber::EnvFilter::try_from_default_env()
                        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
                )
                .with_writer(std::io::stderr)
                .try_init();
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()
                .map_err(|e| CliError::Service(e.to_string()))?;
            rt.block_on(crate::service::serve(config))
                .map_err(|e| CliError::Service(e.to_string()))?;
        }
        Command::Submit {
            input,
            server,
            pipeline,
            output,
            token,
            layout,
            idempotency_key,
        } => {
            let opts = crate::submit::SubmitOptions {
                input,
                server,
                pipeline,
                output,
                token,
                layout,
                idempotency_key,
            };
            crate::submit::run(opts)?;
        }
        Command::Openapi { output } => match output {
            Some(p) => crate::service::api::write_openapi(&p).map_err(|source| IoError::Write {
                path: p.clone(),
                source,
            })?,
            None => println!(
                "{}",
                crate::service::api::openapi()
                    .to_pretty_json()
                    .unwrap_or_default()
            ),
        },
        Command::Probe { url } => {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| CliError::Service(e.to_string()))?;
            let ok = rt.block_on(async {
                let c = reqwest::Client::builder()
                    .timeout(std::time::Duration::from_secs(5))
                    .build()
                    .ok()?;
                c.get(&url)
                    .send()
                    .await
                    .ok()
                    .map(|r| r.status().is_success())
            });
            if ok != Some(true) {
                return Err(CliError::Service(format!("{url} is not healthy")));
            }
        }
        Command::Eval {
            points,
            reference,
            json,
            seed,
            read,
        } => {
            let m = io::read_mesh(&reference)?;
            let idx = MeshIndex::new(m).map_err(|source| CliError::Mesh {
                path: reference.clone(),
                source,
            })?;
            let report = if io::is_mesh_file(&points) {
                let pm = io::read_mesh(&points)?;
                let samples =
                    sampling::sample_uniform(&pm, idx.mesh().vertices.len(), seed ^ 0x5a).positions;
                eval::evaluate_samples(&pm.vertices, &samples, &idx, seed)
            } else {
                let c = io::read_cloud(&points, &read.read_options())?;
                eval::evaluate(&c.positions, &idx, seed)
            };
            if json {
                println!("{}", serde_json::to_string(&report).unwrap_or_default());
            } else {
                let d = report.d2m;
                println!(
                    "D2M  min {:.6e}  max {:.6e}  mean {:.6e}  std {:.6e}",
                    d.min, d.max, d.mean, d.std
                );
                println!("HD   {:.6e}", report.hd);
                println!("CD   {:.6e}", report.cd);
                println!("N    {}", report.n_samples);
            }
        }
    }
    Ok(())
}
