//! The data flow shared by the CLI, the service and the tests: a cloud passes through an
//! ordered list of stages, each reading and writing named per-point attributes. A stage whose
//! inputs are missing gets its prerequisite inserted (projection needs normals).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cloud::PointCloud;
use crate::mls::{Scratch, Surface};
use crate::normals;
use crate::progress::Progress;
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
