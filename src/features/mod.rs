//! Features computed from local representations: model inference, the sharpness field, and
//! what reads it (smoothing, segmentation, the edge graph). Imports `core` and `local` only.

pub mod chains;
pub mod crease_distance;
pub mod edge_points;
pub mod edges;
pub mod field;
pub mod infer;
pub mod jet;
pub mod refit;
pub mod segment;
pub mod sharpness;
pub mod sheets;
pub mod smooth;
pub mod sphere_fit;
pub mod stragglers;
pub mod upsample;
pub mod variation;
