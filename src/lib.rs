//! Crease: fine-feature recovery for scanned point clouds.
//!
//! Data flows through [`pipeline`]: read ([`io`]) → validate ([`cloud`]) → normals
//! ([`normals`]) → proxy surface ([`mls`]) → local representations ([`grid`],
//! [`heightmap`], [`representation`]) → stages. Every radius is in multiples of δ ([`spatial::delta`]).

pub mod cli;
pub mod cloud;
pub mod dataset;
pub mod edges;
pub mod eval;
pub mod grid;
pub mod heightmap;
pub mod infer;
pub mod io;
pub mod kernel;
pub mod mesh;
pub mod mls;
pub mod normals;
pub mod npy;
pub mod pipeline;
pub mod progress;
pub mod representation;
pub mod sampling;
pub mod seed;
pub mod segment;
pub mod service;
pub mod shapes;
pub mod sharpness;
pub mod smooth;
pub mod spatial;
pub mod submit;
pub mod synth;
