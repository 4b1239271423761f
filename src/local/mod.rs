//! Local representations of a point's neighbourhood, built on the core's proxy surface:
//! the radial grid (Algorithm 2), Cartesian heightmaps, and the model input contracts.

pub mod grid;
pub mod heightmap;
pub mod representation;
