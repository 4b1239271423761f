//! Crease: fine-feature recovery for scanned point clouds.
//!
//! The layers, lowest first (see ARCHITECTURE.md; imports point down only):
//! [`core`] (cloud, k-d tree and δ, normals, MLS, meshes) ← [`local`] (radial grid,
//! heightmaps, model input contracts) ← [`features`] (inference, sharpness, smoothing,
//! segmentation, edge graph) ← [`pipeline`] (stages) ← front ends (`cli`, `service`).
//! [`io`] and [`data`] (synthetic shapes, datasets, metrics) sit beside the features.
//! Every radius is in multiples of δ ([`core::spatial::delta`]).

#![warn(missing_docs)]

pub mod core;
pub mod data;
pub mod features;
pub mod io;
pub mod local;
pub mod pipeline;
pub mod render;

#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "service")]
pub mod service;
