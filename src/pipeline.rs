//! The data flow shared by the CLI, the service and the tests: a cloud passes through an
//! ordered list of stages, each reading and writing named per-point attributes. A stage whose
//! inputs are missing gets its prerequisite inserted (projection needs normals).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cloud::PointCloud;
use crate::edges::{self, EdgeGraph, EdgeParams};
use crate::mls::{Scratch, Surface};
use crate::normals;
use crate::progress::Progress;
use crate::segment;
use crate::smooth::{self, Field};
use crate::spatial::{delta, KdTree};

/// Errors raised inside stages.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The cloud is too small for the stage.
    #[error("stage '{stage}' needs at least {need} points, the cloud has {have}")]
    TooFewPoints {
        stage: &'static str,
        need: usize,
        have: usize,
    },
    /// A parameter is out of range.
    #[error("stage '{stage}': {message}")]
    BadParameter {
        stage: &'static str,
        message: String,
    },
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// A model could not be loaded or run.
    #[error(transparent)]
    Model(#[from] crate::infer::InferError),
}

impl PipelineError {
    /// A stable kebab-case code for this error.
    pub fn code(&self) -> &'static str {
        match self {
            PipelineError::TooFewPoints { .. } => "too-few-points",
            PipelineError::BadParameter { .. } => "bad-parameter",
            PipelineError::Cancelled => "cancelled",
            PipelineError::Model(_) => "model-error",
        }
    }
}

/// One pipeline stage with its parameters (radii in δ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "stage", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Stage {
    /// Oriented PCA normals over `k` neighbours.
    Normals {
        /// Neighbourhood size.
        #[serde(default = "default_k")]
        k: usize,
    },
    /// Moves every point onto the MLS proxy surface of kernel radius `radius`·δ.
    Project {
        /// Kernel radius in δ.
        #[serde(default = "default_mls_radius")]
        radius: f32,
    },
    /// Per-point `sharpness` in [0,1] from a CNN on heightmaps of radius `radius`·δ.
    Sharpness {
        /// Model name from models/manifest.json.
        #[serde(default = "default_model")]
        model: String,
        /// Heightmap radius in δ.
        #[serde(default = "default_sharpness_radius")]
        radius: f32,
    },
    /// Feature-aware smoothing with radius `radius`·δ; appends points placed on sharp edges
    /// (`edge` = 1) after the input points. Computes sharpness first when it is missing.
    Smooth {
        /// Smoothing radius R in δ.
        #[serde(default = "default_smooth_radius")]
        radius: f32,
        /// How neighbours across edges are excluded.
        #[serde(default)]
        method: smooth::Method,
        /// Smoothing passes.
        #[serde(default = "default_iterations")]
        iterations: usize,
        /// Place clones of near-edge points on the edges.
        #[serde(default = "default_true")]
        place_edges: bool,
        /// Surface fitted to each point's weighted neighbours.
        #[serde(default)]
        fit: smooth::Fit,
        /// Rings and spokes of the kernel's radial grid (4 to 64).
        #[serde(default = "default_kernel_grid")]
        grid: usize,
    },
    /// A `patch` id per point (0 = largest patch) from flood fill bounded by sharp edges.
    /// Computes sharpness first when it is missing.
    Segment {
        /// Joining rule.
        #[serde(default)]
        method: segment::SegmentMethod,
    },
}

fn default_smooth_radius() -> f32 {
    smooth::DEFAULT_RADIUS
}
fn default_kernel_grid() -> usize {
    smooth::KERNEL_GRID
}
fn default_iterations() -> usize {
    smooth::DEFAULT_ITERATIONS
}
fn default_true() -> bool {
    true
}

fn default_model() -> String {
    crate::sharpness::DEFAULT_MODEL.to_string()
}
fn default_sharpness_radius() -> f32 {
    crate::sharpness::DEFAULT_RADIUS
}

fn default_k() -> usize {
    normals::DEFAULT_K
}
fn default_mls_radius() -> f32 {
    crate::mls::DEFAULT_RADIUS
}

impl Stage {
    /// The stage's name as used in job specs.
    pub fn name(&self) -> &'static str {
        match self {
            Stage::Normals { .. } => "normals",
            Stage::Project { .. } => "project",
            Stage::Sharpness { .. } => "sharpness",
            Stage::Smooth { .. } => "smooth",
            Stage::Segment { .. } => "segment",
        }
    }
}

/// Runs `stages` in order on `cloud`, inserting normals where a stage needs them.
pub fn run(
    cloud: &mut PointCloud,
    stages: &[Stage],
    progress: &Progress,
) -> Result<(), PipelineError> {
    for stage in stages {
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        match stage {
            Stage::Normals { k } => compute_normals(cloud, *k, progress)?,
            Stage::Project { radius } => {
                if cloud.normals.is_none() {
                    compute_normals(cloud, normals::DEFAULT_K, progress)?;
                }
                project(cloud, *radius, progress)?;
            }
            Stage::Sharpness { model, radius } => {
                if cloud.normals.is_none() {
                    compute_normals(cloud, normals::DEFAULT_K, progress)?;
                }
                sharpness(cloud, model, *radius, progress)?;
            }
            Stage::Smooth {
                radius,
                method,
                iterations,
                place_edges,
                fit,
                grid,
            } => {
                let p = smooth::Params {
                    radius: *radius,
                    method: *method,
                    iterations: *iterations,
                    place_edges: *place_edges,
                    fit: *fit,
                    grid: *grid,
                    ..Default::default()
                };
                smooth_cloud(cloud, &p, progress)?;
            }
            Stage::Segment { method } => {
                let p = segment::SegmentParams {
                    method: *method,
                    ..Default::default()
                };
                segment_cloud(cloud, &p, progress)?;
            }
        }
    }
    if progress.is_cancelled() {
        return Err(PipelineError::Cancelled);
    }
    Ok(())
}

/// Computes oriented normals with `k` neighbours, replacing any present.
pub fn compute_normals(
    cloud: &mut PointCloud,
    k: usize,
    progress: &Progress,
) -> Result<(), PipelineError> {
    if !(3..=512).contains(&k) {
        return Err(PipelineError::BadParameter {
            stage: "normals",
            message: format!("k = {k}; use 3 to 512"),
        });
    }
    if cloud.len() < 3 {
        return Err(PipelineError::TooFewPoints {
            stage: "normals",
            need: 3,
            have: cloud.len(),
        });
    }
    let tree = KdTree::new(&cloud.positions);
    cloud.normals = Some(normals::compute(&cloud.positions, &tree, k, progress));
    Ok(())
}

/// Projects every point onto the MLS surface with kernel radius `radius`·δ.
pub fn project(
    cloud: &mut PointCloud,
    radius: f32,
    progress: &Progress,
) -> Result<(), PipelineError> {
    if !(radius > 0.0 && radius <= 100.0) {
        return Err(PipelineError::BadParameter {
            stage: "project",
            message: format!("radius = {radius}; use (0, 100] δ"),
        });
    }
    if cloud.len() < 2 {
        return Err(PipelineError::TooFewPoints {
            stage: "project",
            need: 2,
            have: cloud.len(),
        });
    }
    let tree = KdTree::new(&cloud.positions);
    let d = delta(&cloud.positions, &tree);
    let Some(nrm) = cloud.normals.as_deref() else {
        return Err(PipelineError::BadParameter {
            stage: "project",
            message: "the cloud has no normals".into(),
        });
    };
    let surface = Surface::new(&cloud.positions, nrm, &tree, radius * d);
    let out: Vec<_> = progress.map_indexed(cloud.len(), "project", |i| {
        thread_local!(static S: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default()));
        S.with(|s| {
            let mut s = s.borrow_mut();
            s.invalidate();
            let pr = surface.project(cloud.positions[i], nrm[i], &mut s);
            (pr.point, pr.normal)
        })
    });
    if progress.is_cancelled() {
        return Err(PipelineError::Cancelled);
    }
    let (p, n): (Vec<_>, Vec<_>) = out.into_par_iter().unzip();
    cloud.positions = p;
    cloud.normals = Some(n);
    Ok(())
}

/// Adds the `sharpness` column from model `model` with heightmaps of radius `radius`·δ.
pub fn sharpness(
    cloud: &mut PointCloud,
    model: &str,
    radius: f32,
    progress: &Progress,
) -> Result<(), PipelineError> {
    if !(radius > 0.0 && radius <= 50.0) {
        return Err(PipelineError::BadParameter {
            stage: "sharpness",
            message: format!("radius = {radius}; use (0, 50] δ"),
        });
    }
    if cloud.len() < 2 {
        return Err(PipelineError::TooFewPoints {
            stage: "sharpness",
            need: 2,
            have: cloud.len(),
        });
    }
    let m = crate::infer::cached(model)?;
    let Some(nrm) = cloud.normals.as_deref() else {
        return Err(PipelineError::BadParameter {
            stage: "sharpness",
            message: "the cloud has no normals".into(),
        });
    };
    let s = crate::sharpness::compute(&cloud.positions, nrm, &m, radius, progress)?;
    if progress.is_cancelled() {
        return Err(PipelineError::Cancelled);
    }
    // Lengths match by construction.
    let _ = cloud.set_attribute("sharpness", crate::cloud::AttrData::F32(s));
    Ok(())
}

/// Adds normals, and the sharpness field of `model`, where the cloud lacks them; returns
/// the sharpness column.
pub fn ensure_sharpness(
    cloud: &mut PointCloud,
    model: &str,
    stage: &'static str,
    progress: &Progress,
) -> Result<Vec<f32>, PipelineError> {
    if cloud.len() < 8 {
        return Err(PipelineError::TooFewPoints {
            stage,
            need: 8,
            have: cloud.len(),
        });
    }
    if cloud.normals.is_none() {
        compute_normals(cloud, normals::DEFAULT_K, progress)?;
    }
    if cloud.attribute("sharpness").is_none() {
        sharpness(cloud, model, crate::sharpness::DEFAULT_RADIUS, progress)?;
    }
    Ok(cloud
        .attribute("sharpness")
        .map(|a| (0..a.len()).map(|i| a.get_f32(i).clamp(0.0, 1.0)).collect())
        .unwrap_or_default())
}

/// Runs `f` on the cloud's [`Field`] (positions, normals, `sharpness`, tree, δ), computing
/// normals and sharpness first where missing; fails with `Cancelled` if the run was.
fn with_field<T>(
    cloud: &mut PointCloud,
    stage: &'static str,
    progress: &Progress,
    f: impl FnOnce(&Field) -> T,
) -> Result<(T, Vec<f32>), PipelineError> {
    let s = ensure_sharpness(cloud, crate::sharpness::DEFAULT_MODEL, stage, progress)?;
    let tree = KdTree::new(&cloud.positions);
    let field = Field {
        positions: &cloud.positions,
        normals: cloud.normals.as_deref().unwrap_or_default(),
        sharpness: &s,
        tree: &tree,
        delta: delta(&cloud.positions, &tree),
    };
    let out = f(&field);
    if progress.is_cancelled() {
        return Err(PipelineError::Cancelled);
    }
    Ok((out, s))
}

/// Smooths the cloud (§3.3) and appends the points placed on edges with `edge` = 1.
pub fn smooth_cloud(
    cloud: &mut PointCloud,
    p: &smooth::Params,
    progress: &Progress,
) -> Result<(), PipelineError> {
    if !(p.radius > 0.0 && p.radius <= 50.0) {
        return Err(PipelineError::BadParameter {
            stage: "smooth",
            message: format!("radius = {}; use (0, 50] δ", p.radius),
        });
    }
    if !(1..=20).contains(&p.iterations) {
        return Err(PipelineError::BadParameter {
            stage: "smooth",
            message: format!("iterations = {}; use 1 to 20", p.iterations),
        });
    }
    if !(4..=64).contains(&p.grid) {
        return Err(PipelineError::BadParameter {
            stage: "smooth",
            message: format!("grid = {}; use 4 to 64 rings and spokes", p.grid),
        });
    }
    let (out, mut s) = with_field(cloud, "smooth", progress, |f| {
        let graph = p
            .method
            .needs_graph()
            .then(|| edges::extract(f, &EdgeParams::default(), progress));
        smooth::smooth(
            f.positions,
            f.normals,
            f.sharpness,
            f.delta,
            p,
            graph.as_ref(),
            progress,
        )
    })?;
    let n0 = cloud.len();
    let mut edge: Vec<u32> = match cloud.attribute("edge") {
        Some(a) => (0..n0).map(|i| a.get_f32(i) as u32).collect(),
        None => vec![0; n0],
    };
    cloud.positions = out.positions;
    cloud.normals = Some(out.normals);
    cloud.append(&out.edge_positions, &out.edge_normals);
    s.extend_from_slice(&out.edge_sharpness);
    edge.resize(cloud.len(), 1);
    // Lengths match by construction.
    let _ = cloud.set_attribute("sharpness", crate::cloud::AttrData::F32(s));
    let _ = cloud.set_attribute("edge", crate::cloud::AttrData::U32(edge));
    Ok(())
}

/// Adds the `patch` column (§3.3.3).
pub fn segment_cloud(
    cloud: &mut PointCloud,
    p: &segment::SegmentParams,
    progress: &Progress,
) -> Result<(), PipelineError> {
    let (patch, _) = with_field(cloud, "segment", progress, |f| {
        segment::segment(f, p, progress)
    })?;
    let _ = cloud.set_attribute("patch", crate::cloud::AttrData::U32(patch));
    Ok(())
}

/// Extracts the edge graph (§3.3.4) of the cloud.
pub fn edge_graph(
    cloud: &mut PointCloud,
    p: &EdgeParams,
    progress: &Progress,
) -> Result<EdgeGraph, PipelineError> {
    Ok(with_field(cloud, "edges", progress, |f| edges::extract(f, p, progress))?.0)
}
