//! The data flow shared by the CLI, the service and the tests: a cloud passes through an
//! ordered list of stages, each reading and writing named per-point attributes. A stage whose
//! inputs are missing gets its prerequisite inserted (smooth needs sharpness needs normals).
//!
//! [`Stage`] owns every parameter's default and range; the CLI parses its flags into a
//! `Stage` and the API deserialises the same JSON. [`Run`] carries the cloud from stage to
//! stage together with its k-d tree and δ, built once and rebuilt only after a stage moves
//! points (`project`, `smooth`).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::core::cloud::{AttrData, PointCloud};
use crate::core::mls::{Scratch, Surface};
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::spatial::{delta, KdTree};
use crate::features::chains;
use crate::features::edges::{self, EdgeGraph, EdgeParams};
use crate::features::field::Field;
use crate::features::infer;
use crate::features::segment;
use crate::features::smooth;
use crate::features::upsample;
use crate::features::{crease_distance, sharpness};
use crate::local::representation::Cloud;

/// Errors raised inside stages.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The cloud is too small for the stage.
    #[error("stage '{stage}' needs at least {need} points, the cloud has {have}")]
    TooFewPoints {
        /// Stage name.
        stage: &'static str,
        /// Points the stage needs.
        need: usize,
        /// Points the cloud has.
        have: usize,
    },
    /// A parameter is out of range.
    #[error("stage '{stage}': {param} = {value}; use {range}")]
    BadParameter {
        /// Stage name.
        stage: &'static str,
        /// Parameter name as in job specs (the CLI flag is `--` plus it, `_` as `-`).
        param: &'static str,
        /// The value given.
        value: String,
        /// The accepted range.
        range: &'static str,
    },
    /// The stage list is not a pipeline.
    #[error("{0}")]
    BadPipeline(String),
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// A model could not be loaded or run.
    #[error(transparent)]
    Model(#[from] infer::InferError),
}

impl PipelineError {
    /// A stable kebab-case code for this error.
    pub fn code(&self) -> &'static str {
        match self {
            PipelineError::TooFewPoints { .. } => "too-few-points",
            PipelineError::BadParameter { .. } => "bad-parameter",
            PipelineError::BadPipeline(_) => "bad-pipeline",
            PipelineError::Cancelled => "cancelled",
            PipelineError::Model(_) => "model-error",
        }
    }

    /// True for errors in the request (parameters, stage order), not in the run.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            PipelineError::BadParameter { .. } | PipelineError::BadPipeline(_)
        )
    }
}

/// One pipeline stage with its parameters (radii in δ). Missing JSON fields take the
/// defaults below, which the CLI's flags share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(tag = "stage", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Stage {
    /// Oriented PCA normals over `k` neighbours.
    Normals {
        /// Neighbourhood size (3 to 512).
        #[serde(default = "defaults::k")]
        k: usize,
    },
    /// Moves every point onto the MLS proxy surface of kernel radius `radius`·δ.
    Project {
        /// Kernel radius in δ, (0, 100].
        #[serde(default = "defaults::mls_radius")]
        radius: f32,
    },
    /// Per-point `sharpness` in [0,1] from a CNN on neighbourhoods of radius `radius`·δ.
    Sharpness {
        /// Model name from models/manifest.json.
        #[serde(default = "defaults::model")]
        model: String,
        /// Neighbourhood radius in δ, (0, 50].
        #[serde(default = "defaults::sharpness_radius")]
        radius: f32,
        /// Recompute the field from each point's faces (`crease_distance`): its distance to
        /// the crease of two faces across its own face, 0 where its neighbourhood is one face;
        /// on by default, `false` for the network's output alone.
        #[serde(default = "defaults::refine")]
        refine: bool,
    },
    /// Feature-aware smoothing with radius `radius`·δ; appends points placed on sharp edges
    /// (`edge` = 1) after the input points. A barrier method computes sharpness first when it
    /// is missing; `sheets` (the default) reads none.
    Smooth {
        /// Smoothing radius R in δ, (0, 50].
        #[serde(default = "defaults::smooth_radius")]
        radius: f32,
        /// How the surface near edges is found (`sheets`) or neighbours across them are
        /// excluded (the barrier methods).
        #[serde(default)]
        method: smooth::Method,
        /// Smoothing passes (1 to 20); when absent, the method's default (3 for `sheets`, 2
        /// for the others). A run records the number it used.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        iterations: Option<usize>,
        /// Place clones of near-edge points on the edges.
        #[serde(default = "defaults::yes")]
        place_edges: bool,
        /// Surface fitted to each point's weighted neighbours.
        #[serde(default)]
        fit: smooth::Fit,
        /// Rings and spokes of the kernel's radial grid (4 to 64).
        #[serde(default = "defaults::kernel_grid")]
        grid: usize,
        /// Barrier sharpness s_min in [0,1].
        #[serde(default = "defaults::s_min")]
        s_min: f32,
        /// Sharpness model, used when the cloud has no `sharpness`.
        #[serde(default = "defaults::model")]
        model: String,
    },
    /// A `patch` id per point (0 = largest patch) from flood fill bounded by sharp edges.
    /// Computes sharpness first when it is missing.
    Segment {
        /// Joining rule.
        #[serde(default)]
        method: segment::SegmentMethod,
        /// Flood-fill radius in δ, (0, 50].
        #[serde(default = "defaults::segment_radius")]
        radius: f32,
        /// Patches with fewer points are merged into their neighbours.
        #[serde(default = "defaults::min_patch")]
        min_patch: usize,
        /// Sharpness model, used when the cloud has no `sharpness`.
        #[serde(default = "defaults::model")]
        model: String,
    },
    /// Super-resolution (§5.2): appends the points an image network reads off each point's
    /// dense heightmap after the input points, with normals.
    Upsample {
        /// Sampling pattern of §5.2.3 (and the radius of the factor mode).
        #[serde(default)]
        mode: upsample::Mode,
        /// Exact total, 1 to 256: the output holds `factor` × the input's points (the input's
        /// included); none = the mode's pattern (16 or 256 new points per point).
        #[serde(default)]
        factor: Option<usize>,
        /// Give the new points a `sharpness`: the input's field (computed when missing) carried
        /// to them and, where it puts an edge near, the distance to the crease of the new
        /// cloud's faces.
        #[serde(default)]
        sharpness: bool,
        /// Super-resolution model from models/manifest.json.
        #[serde(default = "defaults::upsample_model")]
        model: String,
        /// Sharpness model, used with `sharpness` for the input when it has no field.
        #[serde(default = "defaults::model")]
        sharpness_model: String,
    },
    /// The edge graph of the sharp features (§3.3.4). Ends a pipeline: its result is a graph.
    Edges {
        /// How the graph is built: the smoothing's edge points linked (`creases`), or
        /// Algorithm 5 on the sharpness field (`trace`).
        #[serde(default)]
        method: edges::EdgeMethod,
        /// Step length r_n in δ, (0, 20] (`trace`).
        #[serde(default = "defaults::step")]
        step: f32,
        /// Sharpness threshold of edge points, (0, 1) (`trace`).
        #[serde(default = "defaults::threshold")]
        threshold: f32,
        /// Sharpness model, used by `trace` when the cloud has no `sharpness`.
        #[serde(default = "defaults::model")]
        model: String,
    },
}

pub mod tiled;

/// The default of every stage parameter; the CLI's flags use the same functions.
pub mod defaults {
    use crate::core::{mls, normals};
    use crate::features::{edges, segment, sharpness, smooth, upsample};

    /// Normals: neighbours.
    pub fn k() -> usize {
        normals::DEFAULT_K
    }
    /// Project: MLS kernel radius in δ.
    pub fn mls_radius() -> f32 {
        mls::DEFAULT_RADIUS
    }
    /// The default sharpness model.
    pub fn model() -> String {
        sharpness::DEFAULT_MODEL.to_string()
    }
    /// Sharpness: refine the field from the faces.
    pub fn refine() -> bool {
        sharpness::DEFAULT_REFINE
    }
    /// Sharpness: neighbourhood radius in δ.
    pub fn sharpness_radius() -> f32 {
        sharpness::DEFAULT_RADIUS
    }
    /// Smooth: radius R in δ.
    pub fn smooth_radius() -> f32 {
        smooth::DEFAULT_RADIUS
    }
    /// Smooth: rings and spokes of the kernel grid.
    pub fn kernel_grid() -> usize {
        smooth::KERNEL_GRID
    }
    /// Smooth: barrier sharpness.
    pub fn s_min() -> f32 {
        smooth::S_MIN
    }
    /// Smooth: place points on edges.
    pub fn yes() -> bool {
        true
    }
    /// Segment: flood-fill radius in δ.
    pub fn segment_radius() -> f32 {
        segment::DEFAULT_RADIUS
    }
    /// Segment: smallest patch in points.
    pub fn min_patch() -> usize {
        segment::DEFAULT_MIN_PATCH
    }
    /// Upsample: the super-resolution model.
    pub fn upsample_model() -> String {
        upsample::DEFAULT_MODEL.to_string()
    }
    /// Edges: step length in δ.
    pub fn step() -> f32 {
        edges::DEFAULT_STEP
    }
    /// Edges: sharpness threshold.
    pub fn threshold() -> f32 {
        edges::DEFAULT_THRESHOLD
    }
}

fn check<T: PartialOrd + std::fmt::Display>(
    stage: &'static str,
    param: &'static str,
    v: T,
    ok: bool,
    range: &'static str,
) -> Result<(), PipelineError> {
    if ok {
        Ok(())
    } else {
        Err(PipelineError::BadParameter {
            stage,
            param,
            value: v.to_string(),
            range,
        })
    }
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
            Stage::Upsample { .. } => "upsample",
            Stage::Edges { .. } => "edges",
        }
    }

    /// The stage with the defaults that depend on other parameters filled in, as it runs.
    pub fn resolved(&self) -> Stage {
        let mut s = self.clone();
        if let Stage::Smooth {
            method, iterations, ..
        } = &mut s
        {
            iterations.get_or_insert(method.default_iterations());
        }
        s
    }

    /// The stage of `name` with every parameter at its default.
    pub fn default_of(name: &str) -> Option<Stage> {
        serde_json::from_value(serde_json::json!({ "stage": name })).ok()
    }

    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<(), PipelineError> {
        let n = self.name();
        let pos = |r: f32, max: f32| r > 0.0 && r <= max;
        match self {
            Stage::Normals { k } => check(n, "k", k, (3..=512).contains(k), "3 to 512"),
            Stage::Project { radius } => {
                check(n, "radius", radius, pos(*radius, 100.0), "(0, 100] δ")
            }
            Stage::Sharpness { radius, .. } => {
                check(n, "radius", radius, pos(*radius, 50.0), "(0, 50] δ")
            }
            Stage::Smooth {
                radius,
                iterations,
                grid,
                s_min,
                ..
            } => {
                check(n, "radius", radius, pos(*radius, 50.0), "(0, 50] δ")?;
                if let Some(i) = iterations {
                    check(n, "iterations", i, (1..=20).contains(i), "1 to 20")?;
                }
                let g = (4..=64).contains(grid);
                check(n, "grid", grid, g, "4 to 64 rings and spokes")?;
                check(n, "s_min", s_min, (0.0..=1.0).contains(s_min), "0 to 1")
            }
            Stage::Segment { radius, .. } => {
                check(n, "radius", radius, pos(*radius, 50.0), "(0, 50] δ")
            }
            Stage::Upsample { factor, .. } => match factor {
                Some(f) => {
                    let ok = (1..=upsample::MAX_FACTOR).contains(f);
                    check(
                        n,
                        "factor",
                        f,
                        ok,
                        "1 to 256 (the output's points per input point)",
                    )
                }
                None => Ok(()),
            },
            Stage::Edges {
                step, threshold, ..
            } => {
                check(n, "step", step, pos(*step, 20.0), "(0, 20] δ")?;
                let t = *threshold > 0.0 && *threshold < 1.0;
                check(n, "threshold", threshold, t, "(0, 1)")
            }
        }
    }

    /// Checks a whole pipeline: at least one stage, every stage valid, `edges` only last.
    pub fn validate_all(stages: &[Stage]) -> Result<(), PipelineError> {
        if stages.is_empty() {
            return Err(PipelineError::BadPipeline(
                "the pipeline has no stages; name at least one".into(),
            ));
        }
        for (i, s) in stages.iter().enumerate() {
            s.validate()?;
            if matches!(s, Stage::Edges { .. }) && i + 1 != stages.len() {
                return Err(PipelineError::BadPipeline(
                    "'edges' ends a pipeline (its result is a graph); move it last".into(),
                ));
            }
        }
        Ok(())
    }

    /// The model that computes the field this stage reads when the cloud has none
    /// (smooth, segment, edges).
    fn field_model(&self) -> Option<&str> {
        match self {
            Stage::Smooth { model, method, .. } if method.needs_sharpness() => Some(model),
            Stage::Edges { model, method, .. } if method.needs_sharpness() => Some(model),
            Stage::Segment { model, .. } => Some(model),
            _ => None,
        }
    }
}

/// A model a run used: its manifest name and file checksum.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct ModelUse {
    /// Manifest name.
    pub name: String,
    /// SHA-256 of the ONNX file.
    pub sha256: String,
}

/// What a run did: every stage with its parameters, prerequisites it inserted included, in
/// run order, and the models it used.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
pub struct RanWith {
    /// Stages as run.
    pub stages: Vec<Stage>,
    /// Models used, in first-use order.
    pub models: Vec<ModelUse>,
    /// Points smoothing left where they were because their neighbourhood is degenerate
    /// (duplicates of one position, or a line).
    #[serde(default)]
    pub unmoved: u64,
    /// Points the default (`sheets`) smoothing found off the surface after its passes (an
    /// outlier too far from its neighbours for a surface, or one held past the end of a face)
    /// and put back onto the tangent plane of the nearest point that is not.
    #[serde(default)]
    pub reprojected: u64,
}

/// The k-d tree and δ of the current positions.
struct Index {
    tree: KdTree,
    delta: f32,
}

/// The tree and δ of `pos`, built into `slot` on first use.
fn index<'a>(slot: &'a mut Option<Index>, pos: &[glam::Vec3]) -> &'a Index {
    slot.get_or_insert_with(|| {
        let tree = KdTree::new(pos);
        let delta = delta(pos, &tree);
        Index { tree, delta }
    })
}

/// The cloud's normals, or an error naming the stage that needs them.
fn normals_of<'a>(
    cloud: &'a PointCloud,
    stage: &'static str,
) -> Result<&'a [glam::Vec3], PipelineError> {
    cloud
        .normals
        .as_deref()
        .ok_or(PipelineError::BadPipeline(format!(
            "stage '{stage}' needs normals; add a 'normals' stage before it"
        )))
}

/// A cloud on its way through the stages, with what the stages share.
pub struct Run {
    /// The cloud the stages read and write.
    pub cloud: PointCloud,
    /// The edge graph, once an `edges` stage ran.
    pub graph: Option<EdgeGraph>,
    /// The stages run so far and the models they used.
    pub ran: RanWith,
    index: Option<Index>,
    /// The cloud's normals are this run's PCA normals with the default k (what the models saw).
    normals_are_pca: bool,
}

impl Run {
    /// Starts a run on `cloud`.
    pub fn new(cloud: PointCloud) -> Self {
        Run {
            cloud,
            graph: None,
            ran: RanWith::default(),
            index: None,
            normals_are_pca: false,
        }
    }

    /// Replaces the positions (and normals); the tree and δ are rebuilt on next use.
    fn moved(&mut self) {
        self.index = None;
        self.normals_are_pca = false;
    }

    /// Runs one stage, inserting normals and sharpness where it needs them.
    pub fn stage(&mut self, stage: &Stage, progress: &Progress) -> Result<(), PipelineError> {
        stage.validate()?;
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        // Smooth, segment and edges read the field: use the cloud's, else compute it.
        if let Some(m) = stage.field_model() {
            self.need(stage.name(), 8)?;
            self.ensure_normals(progress)?;
            if self.cloud.attribute("sharpness").is_none() {
                let refine = sharpness::DEFAULT_REFINE;
                self.sharpness(m, sharpness::DEFAULT_RADIUS, refine, progress)?;
                self.ran.stages.push(Stage::Sharpness {
                    model: m.to_string(),
                    radius: sharpness::DEFAULT_RADIUS,
                    refine,
                });
            }
        }
        match stage {
            Stage::Normals { k } => self.normals(*k, progress)?,
            Stage::Project { radius } => {
                self.ensure_normals(progress)?;
                self.project(*radius, progress)?;
            }
            Stage::Sharpness {
                model,
                radius,
                refine,
            } => {
                self.ensure_normals(progress)?;
                self.sharpness(model, *radius, *refine, progress)?;
            }
            Stage::Smooth {
                radius,
                method,
                iterations,
                place_edges,
                fit,
                grid,
                s_min,
                ..
            } => {
                // A method that reads no field still needs normals.
                self.need(stage.name(), 8)?;
                self.ensure_normals(progress)?;
                let p = smooth::Params {
                    radius: *radius,
                    s_min: *s_min,
                    method: *method,
                    iterations: iterations.unwrap_or(method.default_iterations()),
                    place_edges: *place_edges,
                    fit: *fit,
                    grid: *grid,
                };
                self.smooth(&p, progress)?;
            }
            Stage::Segment {
                method,
                radius,
                min_patch,
                ..
            } => {
                let p = segment::SegmentParams {
                    method: *method,
                    radius: *radius,
                    min_patch: *min_patch,
                    ..Default::default()
                };
                let s = self.sharpness_column();
                let patch = self.with_field(&s, progress, |f| segment::segment(f, &p, progress))?;
                let _ = self.cloud.set_attribute("patch", AttrData::U32(patch));
            }
            Stage::Upsample {
                mode,
                factor,
                sharpness,
                model,
                sharpness_model,
            } => {
                self.need(stage.name(), upsample::MIN_POINTS)?;
                self.ensure_normals(progress)?;
                if *sharpness && self.cloud.attribute("sharpness").is_none() {
                    let refine = sharpness::DEFAULT_REFINE;
                    self.sharpness(sharpness_model, sharpness::DEFAULT_RADIUS, refine, progress)?;
                    self.ran.stages.push(Stage::Sharpness {
                        model: sharpness_model.clone(),
                        radius: sharpness::DEFAULT_RADIUS,
                        refine,
                    });
                }
                let p = upsample::Params {
                    mode: *mode,
                    factor: *factor,
                };
                self.upsample(model, &p, *sharpness, progress)?;
            }
            Stage::Edges {
                method: edges::EdgeMethod::Trace,
                step,
                threshold,
                ..
            } => {
                let p = EdgeParams {
                    step: *step,
                    threshold: *threshold,
                    ..Default::default()
                };
                let s = self.sharpness_column();
                let g = self.with_field(&s, progress, |f| edges::extract(f, &p, progress))?;
                self.graph = Some(g);
            }
            Stage::Edges {
                method: edges::EdgeMethod::Creases,
                ..
            } => {
                self.need(stage.name(), 8)?;
                self.ensure_normals(progress)?;
                let g = self.crease_graph(progress)?;
                self.graph = Some(g);
            }
        }
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        self.ran.stages.push(stage.resolved());
        Ok(())
    }

    fn need(&self, stage: &'static str, need: usize) -> Result<(), PipelineError> {
        if self.cloud.len() < need {
            return Err(PipelineError::TooFewPoints {
                stage,
                need,
                have: self.cloud.len(),
            });
        }
        Ok(())
    }

    fn ensure_normals(&mut self, progress: &Progress) -> Result<(), PipelineError> {
        if self.cloud.normals.is_none() {
            self.normals(normals::DEFAULT_K, progress)?;
            self.ran.stages.push(Stage::Normals {
                k: normals::DEFAULT_K,
            });
        }
        Ok(())
    }

    /// Computes oriented normals with `k` neighbours, replacing any present.
    fn normals(&mut self, k: usize, progress: &Progress) -> Result<(), PipelineError> {
        self.need("normals", 3)?;
        let pos = &self.cloud.positions;
        let tree = &index(&mut self.index, pos).tree;
        let n = normals::compute(pos, tree, k, progress);
        self.cloud.normals = Some(n);
        self.normals_are_pca = k == normals::DEFAULT_K;
        Ok(())
    }

    /// Projects every point onto the MLS surface with kernel radius `radius`·δ.
    fn project(&mut self, radius: f32, progress: &Progress) -> Result<(), PipelineError> {
        self.need("project", 2)?;
        let (pos, nrm) = (&self.cloud.positions, normals_of(&self.cloud, "project")?);
        let Index { tree, delta } = index(&mut self.index, pos);
        let surface = Surface::new(pos, nrm, tree, radius * delta);
        let out: Vec<_> = progress.map_indexed(pos.len(), "project", |i| {
            thread_local!(static S: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default()));
            S.with(|s| {
                let mut s = s.borrow_mut();
                s.invalidate();
                let pr = surface.project(pos[i], nrm[i], &mut s);
                (pr.point, pr.normal)
            })
        });
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        let (p, n): (Vec<_>, Vec<_>) = out.into_par_iter().unzip();
        self.cloud.positions = p;
        self.cloud.normals = Some(n);
        self.moved();
        Ok(())
    }

    /// Adds the `sharpness` column from `model` with neighbourhoods of radius `radius`·δ,
    /// with `refine` recomputed near creases from the faces' intersection.
    fn sharpness(
        &mut self,
        model: &str,
        radius: f32,
        refine: bool,
        progress: &Progress,
    ) -> Result<(), PipelineError> {
        self.need("sharpness", 2)?;
        let m = infer::cached(model)?;
        self.used(&m);
        // The models were trained on PCA normals (k = 30); exact mesh or scanner normals jump at
        // an edge where PCA ones bend, and a heightmap in such a frame is not one the model knows.
        let pca = self.model_normals("sharpness", progress)?;
        let given = normals_of(&self.cloud, "sharpness")?;
        let Index { tree, delta } = index(&mut self.index, &self.cloud.positions);
        let c = Cloud {
            positions: &self.cloud.positions,
            normals: pca.as_deref().unwrap_or(given),
            tree,
            delta: *delta,
        };
        let mut s = sharpness::compute(&c, &m, radius, progress)?;
        if refine && !progress.is_cancelled() {
            s = crease_distance::refine(&c, &s, crease_distance::DEFAULT_GATE, progress);
        }
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        // Lengths match by construction.
        let _ = self.cloud.set_attribute("sharpness", AttrData::F32(s));
        Ok(())
    }

    /// Notes a model in the run's record (once).
    fn used(&mut self, m: &infer::Model) {
        if !self.ran.models.iter().any(|u| u.name == m.entry.name) {
            self.ran.models.push(ModelUse {
                name: m.entry.name.clone(),
                sha256: m.entry.sha256.clone(),
            });
        }
    }

    /// PCA normals (k = 30) toward the cloud's own, unless they are those already: what the
    /// models were trained on.
    fn model_normals(
        &mut self,
        stage: &'static str,
        progress: &Progress,
    ) -> Result<Option<Vec<glam::Vec3>>, PipelineError> {
        let given = normals_of(&self.cloud, stage)?;
        let Index { tree, .. } = index(&mut self.index, &self.cloud.positions);
        Ok((!self.normals_are_pca).then(|| {
            normals::pca_toward(
                &self.cloud.positions,
                tree,
                normals::DEFAULT_K,
                given,
                progress,
            )
        }))
    }

    /// Appends the upsampled points; with `sharpness`, carries the input's field to the new
    /// points and refines it where it puts an edge near (see [`Run::refine_sharpness`]).
    fn upsample(
        &mut self,
        model: &str,
        p: &upsample::Params,
        sharpness: bool,
        progress: &Progress,
    ) -> Result<(), PipelineError> {
        let (m, pca) = self.upsample_model(model, progress)?;
        let s_in = sharpness.then(|| self.sharpness_column());
        let given = normals_of(&self.cloud, "upsample")?;
        let Index { tree, delta } = index(&mut self.index, &self.cloud.positions);
        let nrm = pca.as_deref().unwrap_or(given);
        let out = upsample::upsample(&self.cloud.positions, nrm, tree, *delta, p, &m, progress)?;
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        let new_s = s_in
            .as_ref()
            .map(|s| upsample::interpolate(tree, s, &out.positions));
        let d_in = *delta;
        self.cloud.append(&out.positions, &out.normals);
        self.moved();
        if let (Some(mut s), Some(new_s)) = (s_in, new_s) {
            s.extend(new_s);
            let s = self.refine_sharpness(&s, d_in, progress)?;
            // Lengths match by construction.
            let _ = self.cloud.set_attribute("sharpness", AttrData::F32(s));
        }
        Ok(())
    }

    /// The super-resolution model `model`, checked to be one (so a wrong one fails before any
    /// work), recorded as used, with the PCA normals it reads when the cloud's are not those.
    fn upsample_model(
        &mut self,
        model: &str,
        progress: &Progress,
    ) -> Result<(std::sync::Arc<infer::Model>, Option<Vec<glam::Vec3>>), PipelineError> {
        let m = infer::cached(model)?;
        upsample::map_size(&m)?;
        self.used(&m);
        let pca = self.model_normals("upsample", progress)?;
        Ok((m, pca))
    }

    /// The field `carried` from the input (spacing `d_in`) to the upsampled cloud, in the new
    /// cloud's δ, refined from the new cloud's creases ([`upsample::refine_field`]).
    fn refine_sharpness(
        &mut self,
        carried: &[f32],
        d_in: f32,
        progress: &Progress,
    ) -> Result<Vec<f32>, PipelineError> {
        let pca = self.model_normals("upsample", progress)?;
        let given = normals_of(&self.cloud, "upsample")?;
        let Index { tree, delta } = index(&mut self.index, &self.cloud.positions);
        let c = Cloud {
            positions: &self.cloud.positions,
            normals: pca.as_deref().unwrap_or(given),
            tree,
            delta: *delta,
        };
        let s = upsample::refine_field(&c, carried, d_in, progress);
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        Ok(s)
    }

    /// The cloud's `sharpness` column, clamped to [0,1].
    fn sharpness_column(&self) -> Vec<f32> {
        self.cloud
            .attribute("sharpness")
            .map(|a| (0..a.len()).map(|i| a.get_f32(i).clamp(0.0, 1.0)).collect())
            .unwrap_or_default()
    }

    /// Runs `f` on the cloud's [`Field`] with sharpness `s`; fails with `Cancelled` if the run was.
    fn with_field<T>(
        &mut self,
        s: &[f32],
        progress: &Progress,
        f: impl FnOnce(&Field) -> T,
    ) -> Result<T, PipelineError> {
        let Index { tree, delta } = index(&mut self.index, &self.cloud.positions);
        let field = Field::new(
            &self.cloud.positions,
            self.cloud.normals.as_deref().unwrap_or_default(),
            s,
            tree,
            *delta,
        );
        let out = f(&field);
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        Ok(out)
    }

    /// Smooths the cloud (§3.3) and appends the points placed on edges with `edge` = 1.
    fn smooth(&mut self, p: &smooth::Params, progress: &Progress) -> Result<(), PipelineError> {
        let mut s = self.sharpness_column();
        let out = self.with_field(&s, progress, |f| {
            let graph = p
                .method
                .needs_graph()
                .then(|| edges::extract(f, &EdgeParams::default(), progress));
            smooth::smooth(f, p, graph.as_ref(), progress)
        })?;
        self.ran.unmoved += out.degenerate as u64;
        self.ran.reprojected += out.stragglers as u64;
        let cloud = &mut self.cloud;
        let n0 = cloud.len();
        let mut edge: Vec<u32> = match cloud.attribute("edge") {
            Some(a) => (0..n0).map(|i| a.get_f32(i) as u32).collect(),
            None => vec![0; n0],
        };
        cloud.positions = out.positions;
        cloud.normals = Some(out.normals);
        cloud.append(&out.edge_positions, &out.edge_normals);
        edge.resize(cloud.len(), 1);
        // Lengths match by construction. A method that read no field leaves none behind.
        if !s.is_empty() {
            s.extend_from_slice(&out.edge_sharpness);
            let _ = cloud.set_attribute("sharpness", AttrData::F32(s));
        }
        let _ = cloud.set_attribute("edge", AttrData::U32(edge));
        self.moved();
        Ok(())
    }

    /// The edge graph of the cloud's edge points (`edge` = 1, from an earlier `smooth`), or of
    /// those the default smoothing of the cloud places; the cloud itself is left as it is.
    fn crease_graph(&mut self, progress: &Progress) -> Result<EdgeGraph, PipelineError> {
        let placed: Option<Vec<bool>> = self
            .cloud
            .attribute("edge")
            .map(|e| (0..e.len()).map(|i| e.get_f32(i) > 0.5).collect::<Vec<_>>())
            .filter(|m| m.contains(&true));
        let (points, normals, delta) = if let Some(is_edge) = placed {
            let nrm = normals_of(&self.cloud, "edges")?;
            let pos = &self.cloud.positions;
            let (p, n): (Vec<_>, Vec<_>) = (0..pos.len())
                .filter(|&i| is_edge[i])
                .map(|i| (pos[i], nrm[i]))
                .unzip();
            // δ of the surface points: the edge points crowd the creases.
            let surface: Vec<_> = (0..pos.len())
                .filter(|&i| !is_edge[i])
                .map(|i| pos[i])
                .collect();
            let d = delta(&surface, &KdTree::new(&surface));
            (p, n, d)
        } else {
            let s = self.sharpness_column();
            let p = smooth::Params::default();
            let out = self.with_field(&s, progress, |f| smooth::smooth(f, &p, None, progress))?;
            let d = index(&mut self.index, &self.cloud.positions).delta;
            (out.edge_positions, out.edge_normals, d)
        };
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled);
        }
        Ok(chains::link(&points, &normals, delta))
    }
}

/// Runs `stages` in order on `cloud`; returns the run (cloud, graph, what ran).
pub fn run(cloud: PointCloud, stages: &[Stage], progress: &Progress) -> Result<Run, PipelineError> {
    Stage::validate_all(stages)?;
    let mut r = Run::new(cloud);
    for stage in stages {
        r.stage(stage, progress)?;
    }
    Ok(r)
}

/// True for the stages whose output can go out batch by batch ([`Run::stream`]): an
/// `upsample` without `sharpness`.
pub fn streams(stage: &Stage) -> bool {
    matches!(
        stage,
        Stage::Upsample {
            sharpness: false,
            ..
        }
    )
}

/// The parameters and model name of a stage that [`streams`], validated; `how` ends the error
/// for any other stage ("only an upsample stage without sharpness {how}").
fn streamed<'a>(stage: &'a Stage, how: &str) -> Result<(upsample::Params, &'a str), PipelineError> {
    stage.validate()?;
    match stage {
        Stage::Upsample {
            mode,
            factor,
            sharpness: false,
            model,
            ..
        } => Ok((
            upsample::Params {
                mode: *mode,
                factor: *factor,
            },
            model,
        )),
        _ => Err(PipelineError::BadPipeline(format!(
            "only an upsample stage without sharpness {how}"
        ))),
    }
}

/// [`Run::stream`] on a fresh run of `cloud`.
pub fn upsample_streamed<E: From<PipelineError>>(
    cloud: PointCloud,
    stage: &Stage,
    progress: &Progress,
    emit: impl FnMut(&PointCloud) -> Result<(), E>,
) -> Result<RanWith, E> {
    Run::new(cloud).stream(stage, progress, emit)
}

/// Runs `stage` (one that [`streams`]) on the cloud in a file, reading it tile by tile so
/// that memory stays flat however large it is ([`tiled::upsample`]): `open` reads the file
/// afresh (it must hold normals), `max_tile` bounds a tile's points, `scratch` holds the tile
/// files. `emit` gets what [`upsample_streamed`] would hand it; returns the tiles' facts and
/// what ran.
pub fn upsample_tiled<E: From<PipelineError> + From<crate::io::IoError>>(
    open: impl Fn() -> Result<crate::io::stream::Source, crate::io::IoError>,
    stage: &Stage,
    max_tile: u64,
    scratch: &std::path::Path,
    progress: &Progress,
    emit: impl FnMut(&PointCloud) -> Result<(), E>,
) -> Result<(tiled::Tiled, RanWith), E> {
    let (p, model) = streamed(stage, "runs in tiles")?;
    let m = infer::cached(model).map_err(PipelineError::from)?;
    upsample::map_size(&m).map_err(PipelineError::from)?;
    let t = tiled::upsample(open, &p, &m, max_tile, scratch, progress, emit)?;
    let ran = RanWith {
        stages: vec![stage.resolved()],
        models: vec![ModelUse {
            name: m.entry.name.clone(),
            sha256: m.entry.sha256.clone(),
        }],
        ..RanWith::default()
    };
    Ok((t, ran))
}

impl Run {
    /// Runs `stage` (one that [`streams`]) as the run's last and hands the output to `emit`
    /// chunk by chunk: the cloud with its normals first, then each batch of new points, with
    /// the cloud's columns (0 for the new points). The upsampled cloud is never held whole, so
    /// the memory is the cloud's and one batch's; returns what ran.
    pub fn stream<E: From<PipelineError>>(
        mut self,
        stage: &Stage,
        progress: &Progress,
        mut emit: impl FnMut(&PointCloud) -> Result<(), E>,
    ) -> Result<RanWith, E> {
        let (p, model) = streamed(stage, "is streamed; run the others with `run`")?;
        self.need(stage.name(), upsample::MIN_POINTS)?;
        self.ensure_normals(progress)?;
        let (m, pca) = self.upsample_model(model, progress)?;
        emit(&self.cloud)?;
        let template = self.cloud.empty_like();
        if pca.is_some() {
            // Written: only the positions and the model's normals are read from here on.
            self.cloud.normals = None;
            self.cloud.attributes.clear();
        }
        let nrm = match &pca {
            Some(n) => n.as_slice(),
            None => normals_of(&self.cloud, "upsample")?,
        };
        let Index { tree, delta } = index(&mut self.index, &self.cloud.positions);
        let pos = &self.cloud.positions;
        let batches = upsample::Batches::new(pos, nrm, tree, *delta, &p, &m, progress)
            .map_err(PipelineError::from)?;
        for b in batches {
            let b = b.map_err(PipelineError::from)?;
            let mut chunk = template.clone();
            chunk.append(&b.positions, &b.normals);
            emit(&chunk)?;
        }
        if progress.is_cancelled() {
            return Err(PipelineError::Cancelled.into());
        }
        self.ran.stages.push(stage.resolved());
        Ok(self.ran)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;

    #[test]
    fn a_run_counts_the_points_smoothing_put_back_on_the_surface() {
        // A 50 × 50 grid plane of spacing 0.1 with one point 0.77 above it: within R its few
        // neighbours weigh too little for a sheet, so the passes leave it where it is.
        let mut pos: Vec<glam::Vec3> = (0..2_500)
            .map(|k| glam::Vec3::new((k % 50) as f32 * 0.1, (k / 50) as f32 * 0.1, 0.0))
            .collect();
        let at = 25 * 50 + 25;
        pos[at].z = 0.77;
        let mut c = PointCloud::from_positions(pos);
        c.normals = Some(vec![glam::Vec3::Z; 2_500]);
        let smooth: Stage = serde_json::from_str(r#"{"stage":"smooth"}"#).unwrap();
        let r = run(c, &[smooth], &Progress::hidden()).unwrap();
        assert!(r.ran.reprojected >= 1, "{:?}", r.ran);
        assert!(
            r.cloud.positions[at].z.abs() < 0.05,
            "{}",
            r.cloud.positions[at]
        );
        let json = serde_json::to_value(&r.ran).unwrap();
        assert_eq!(json["reprojected"], r.ran.reprojected);
    }

    #[test]
    fn a_run_records_the_prerequisites_it_inserted_and_reuses_its_index_until_points_move() {
        let c = sample_uniform(&shapes::icosphere(1.0, 3), 2_000, 1);
        let bare = PointCloud::from_positions(c.positions);
        let stages = [Stage::Project { radius: 3.0 }];
        let r = run(bare, &stages, &Progress::hidden()).unwrap();
        assert_eq!(
            r.ran.stages,
            vec![Stage::Normals { k: 30 }, Stage::Project { radius: 3.0 }]
        );
        assert!(r.ran.models.is_empty());
        assert!(
            r.index.is_none(),
            "projection moved the points: the index is stale"
        );
        let mut r = Run::new(r.cloud);
        r.stage(&Stage::Normals { k: 12 }, &Progress::hidden())
            .unwrap();
        assert!(
            r.index.is_some(),
            "normals keep the points, so the index stays"
        );
        assert_eq!(r.ran.stages, vec![Stage::Normals { k: 12 }]);
    }

    /// Share of `g`'s vertices within `reach` of a cube edge, and whether every edge's
    /// midpoint is within 2 × `reach` of a vertex.
    fn on_cube_edges(
        g: &EdgeGraph,
        feats: &[crate::data::synth::Feature],
        reach: f32,
    ) -> (f32, bool) {
        let near = g
            .points
            .iter()
            .filter(|p| feats.iter().any(|f| f.distance(**p) < reach))
            .count();
        let covered = feats.iter().all(|f| match f {
            crate::data::synth::Feature::Segment(a, b) => {
                let m = (*a + *b) * 0.5;
                g.points.iter().any(|p| p.distance(m) < 2.0 * reach)
            }
            _ => true,
        });
        (near as f32 / g.points.len().max(1) as f32, covered)
    }

    #[test]
    fn a_streamed_upsample_writes_the_cloud_a_whole_run_holds_in_batches() {
        let sampled = sample_uniform(&shapes::icosphere(1.0, 3), 3 * upsample::BATCH / 2, 2);
        let tag: Vec<u32> = (0..sampled.len() as u32).collect();
        let up: Stage = serde_json::from_str(r#"{"stage":"upsample","factor":3}"#).unwrap();
        let p = Progress::hidden();
        // With the mesh's normals (the model reads PCA normals, and the given ones are written),
        // and without normals (the run computes them).
        for given in [true, false] {
            let mut c = sampled.clone();
            if !given {
                c.normals = None;
            }
            c.set_attribute("tag", AttrData::U32(tag.clone())).unwrap();
            let whole = run(c.clone(), std::slice::from_ref(&up), &p).unwrap();
            let mut chunks: Vec<PointCloud> = Vec::new();
            let ran = upsample_streamed(c.clone(), &up, &p, |chunk| {
                chunks.push(chunk.clone());
                Ok::<(), PipelineError>(())
            })
            .unwrap();
            assert_eq!(ran, whole.ran, "the same stages and models");
            // The input first, then one chunk per batch of seeds.
            assert_eq!(chunks.len(), 1 + c.len().div_ceil(upsample::BATCH));
            assert_eq!(chunks[0].positions, c.positions);
            if given {
                assert_eq!(chunks[0].normals, c.normals);
            }
            let mut joined = chunks[0].clone();
            for ch in chunks.drain(1..) {
                assert!(
                    ch.len() <= 2 * upsample::BATCH,
                    "a batch holds its seeds' points only"
                );
                joined.concat(ch).unwrap();
            }
            assert_eq!(joined.len(), 3 * c.len());
            assert_eq!(
                joined.positions, whole.cloud.positions,
                "given normals: {given}"
            );
            assert_eq!(joined.normals, whole.cloud.normals);
            assert_eq!(joined.attributes, whole.cloud.attributes);
        }
        // Only a plain upsample streams, and only with a super-resolution model; either fails
        // before anything is written.
        let mut wrote = 0;
        let mut count = |_: &PointCloud| {
            wrote += 1;
            Ok::<(), PipelineError>(())
        };
        let sharp: Stage =
            serde_json::from_str(r#"{"stage":"upsample","factor":3,"sharpness":true}"#).unwrap();
        let e = upsample_streamed(sampled.clone(), &sharp, &p, &mut count).unwrap_err();
        assert_eq!(e.code(), "bad-pipeline");
        let other: Stage =
            serde_json::from_str(r#"{"stage":"upsample","factor":3,"model":"sharpness-hm-stn"}"#)
                .unwrap();
        let e = upsample_streamed(sampled, &other, &p, &mut count).unwrap_err();
        assert_eq!(e.code(), "model-error");
        assert_eq!(wrote, 0);
    }

    #[test]
    fn upsampled_sharpness_near_a_cube_s_edges_beats_the_carried_field() {
        use crate::data::synth;
        let mesh = shapes::cube(1.0);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let mut c = crate::core::sampling::sample_poisson(&mesh, 3_000, 5);
        let d_in = delta(&c.positions, &KdTree::new(&c.positions));
        let exact = synth::ground_truth_segments(&c.positions, &feats, d_in);
        c.set_attribute("sharpness", AttrData::F32(exact.clone()))
            .unwrap();
        let n = c.len();
        let up: Stage =
            serde_json::from_str(r#"{"stage":"upsample","factor":4,"sharpness":true}"#).unwrap();
        let out = run(c, &[up], &Progress::hidden()).unwrap().cloud;
        let d_new = delta(&out.positions, &KdTree::new(&out.positions));
        let truth = synth::ground_truth_segments(&out.positions, &feats, d_new);
        let s = out.attribute_f32("sharpness").unwrap();
        // The input's exact field carried to the new points and re-expressed in the new δ.
        let tree = KdTree::new(&out.positions[..n]);
        let carried = upsample::interpolate(&tree, &exact, &out.positions[n..]);
        let ratio = d_in / d_new;
        let (mut err, mut err_carried, mut m) = (0f32, 0f32, 0);
        for (j, &t) in truth[n..].iter().enumerate() {
            if t > 0.0 {
                let c = (1.0 - ratio * (1.0 - carried[j])).max(0.0);
                err += (s[n + j] - t).abs();
                err_carried += (c - t).abs();
                m += 1;
            }
        }
        let (err, err_carried) = (err / m as f32, err_carried / m as f32);
        assert!(m > 1000, "{m} new points near the edges");
        assert!(
            err < 0.05 && err < 0.5 * err_carried,
            "mean |s − truth| {err}, carried {err_carried}, over {m} new points near the edges"
        );
    }

    #[test]
    fn at_noise_the_crease_graph_lies_on_the_edges_where_tracing_the_exact_field_does_not() {
        use crate::data::synth;
        let mesh = shapes::cube(1.0);
        let mut c = sample_uniform(&mesh, 20_000, 3);
        let d = delta(&c.positions, &KdTree::new(&c.positions));
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d);
        crate::core::sampling::add_normal_noise(&mut c, 1.5 * d, 4);
        c.normals = None;
        let p = Progress::hidden();
        let c = run(c, &[Stage::Normals { k: 30 }], &p).unwrap().cloud;
        let graph =
            |cloud: PointCloud, stages: &[Stage]| run(cloud, stages, &p).unwrap().graph.unwrap();

        let creases = graph(c.clone(), &[Stage::default_of("edges").unwrap()]);
        let (on, covered) = on_cube_edges(&creases, &feats, d);
        assert!(
            on >= 0.9 && covered,
            "creases: {on} of the vertices within 1δ, all edges covered: {covered}"
        );

        // The same cloud smoothed first: its edge points are linked, not placed again.
        let smoothed = graph(
            c.clone(),
            &[
                Stage::default_of("smooth").unwrap(),
                Stage::default_of("edges").unwrap(),
            ],
        );
        let (on_smoothed, _) = on_cube_edges(&smoothed, &feats, d);
        assert!(
            on_smoothed >= 0.7,
            "smooth, then creases: {on_smoothed} within 1δ"
        );

        // Algorithm 5 on the exact field: its vertices stay on the noisy points.
        let mut exact = c;
        exact.set_attribute("sharpness", AttrData::F32(gt)).unwrap();
        let trace: Stage = serde_json::from_str(r#"{"stage":"edges","method":"trace"}"#).unwrap();
        let traced = graph(exact, &[trace]);
        let (on_traced, _) = on_cube_edges(&traced, &feats, d);
        assert!(
            on_traced < 0.6,
            "trace on the exact field: {on_traced} within 1δ, creases {on}"
        );
    }

    #[test]
    fn edges_must_end_the_pipeline_and_ranges_are_checked_before_any_work() {
        let e = Stage::default_of("edges").unwrap();
        let n = Stage::default_of("normals").unwrap();
        let err = Stage::validate_all(&[e.clone(), n.clone()]).unwrap_err();
        assert_eq!(err.code(), "bad-pipeline");
        assert!(Stage::validate_all(&[n, e]).is_ok());
        let mut bad = Stage::default_of("smooth").unwrap();
        if let Stage::Smooth { s_min, .. } = &mut bad {
            *s_min = 2.0;
        }
        assert!(matches!(
            bad.validate(),
            Err(PipelineError::BadParameter { param: "s_min", .. })
        ));
        assert_eq!(Stage::validate_all(&[]).unwrap_err().code(), "bad-pipeline");
    }

    #[test]
    fn smoothing_without_passes_given_runs_and_records_its_methods_default() {
        let c = sample_uniform(&shapes::icosphere(1.0, 3), 1_500, 2);
        let passes = |spec: serde_json::Value| {
            let stage: Stage = serde_json::from_value(spec).unwrap();
            let cloud = PointCloud::from_positions(c.positions.clone());
            let r = run(cloud, &[stage], &Progress::hidden()).unwrap();
            match r.ran.stages.last() {
                Some(Stage::Smooth {
                    method, iterations, ..
                }) => (*method, *iterations),
                other => panic!("{other:?}"),
            }
        };
        let sheets = passes(serde_json::json!({"stage": "smooth"}));
        assert_eq!(
            sheets,
            (smooth::Method::Sheets, Some(smooth::SHEETS_ITERATIONS))
        );
        let kernel = passes(serde_json::json!({"stage": "smooth", "method": "local-planes"}));
        assert_eq!(kernel, (smooth::Method::LocalPlanes, Some(2)));
        let given = passes(serde_json::json!({"stage": "smooth", "iterations": 1}));
        assert_eq!(given.1, Some(1));
        let zero: Stage =
            serde_json::from_value(serde_json::json!({"stage": "smooth", "iterations": 0}))
                .unwrap();
        assert!(matches!(
            zero.validate(),
            Err(PipelineError::BadParameter {
                param: "iterations",
                ..
            })
        ));
    }

    #[test]
    fn regression_sharpness_reads_pca_normals_not_the_exact_mesh_normals_a_cloud_carries() {
        // A cube sampled with its exact face normals: at an edge they jump by 90°, where the
        // PCA normals the models were trained on bend. The field must not depend on which the
        // file carried (measured: recall 0.16 against 0.62 on a generated part before the fix).
        let exact = sample_uniform(&shapes::cube(1.0), 6_000, 2);
        let stage = Stage::Sharpness {
            model: sharpness::DEFAULT_MODEL.into(),
            radius: 8.0,
            refine: false,
        };
        let with_exact = run(
            exact.clone(),
            std::slice::from_ref(&stage),
            &Progress::hidden(),
        )
        .unwrap();
        let bare = PointCloud::from_positions(exact.positions.clone());
        let with_pca = run(bare, &[stage], &Progress::hidden()).unwrap();
        let a = with_exact.cloud.attribute_f32("sharpness").unwrap();
        let b = with_pca.cloud.attribute_f32("sharpness").unwrap();
        let differ = a
            .iter()
            .zip(b)
            .filter(|(x, y)| (*x - *y).abs() > 1e-4)
            .count();
        assert_eq!(differ, 0, "{differ} of {} points differ", a.len());
        // And the cloud keeps its own normals.
        assert_eq!(with_exact.cloud.normals, exact.normals);
    }
}
