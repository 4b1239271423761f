//! Data generators beside the features: training shapes with exact ground truth, training
//! datasets, and the evaluation metrics. Imports `core`, `local` and `io`.

pub mod curves;
pub mod dataset;
pub mod eval;
pub mod field_score;
pub mod smooth_score;
pub mod synth;
pub mod upsample_eval;
pub mod upsample_pairs;
