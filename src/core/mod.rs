//! Geometry core: point clouds, the k-d tree and δ, normals, MLS projection, meshes with their
//! BVH, samplers and virtual scans, seeded randomness, and progress with cancellation. Imports nothing above it.

pub mod cloud;
pub mod distance;
pub mod kernel;
pub mod lanes;
pub mod linalg;
pub mod mesh;
pub mod mls;
pub mod normals;
pub mod progress;
pub mod sampling;
pub mod scan;
pub mod seed;
pub mod shapes;
pub mod spatial;
pub mod tiles;
