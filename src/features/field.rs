//! The sharpness field over an oriented cloud: what smoothing, segmentation and the edge graph read.

use glam::Vec3;

use crate::core::mls::Surface;
use crate::core::spatial::KdTree;

/// An oriented cloud with its sharpness field and kd-tree: what every kernel reads.
pub struct Field<'a> {
    /// Positions.
    pub positions: &'a [Vec3],
    /// Unit normals, consistently oriented.
    pub normals: &'a [Vec3],
    /// Sharpness in [0,1].
    pub sharpness: &'a [f32],
    /// Tree over `positions`.
    pub tree: &'a KdTree,
    /// δ of the cloud (input units).
    pub delta: f32,
}

impl<'a> Field<'a> {
    /// The MLS proxy surface (r = 3δ) that interpolates sharpness.
    pub fn surface(&self) -> Surface<'a> {
        crate::local::representation::Cloud {
            positions: self.positions,
            normals: self.normals,
            tree: self.tree,
            delta: self.delta,
        }
        .surface()
        .with_attribute(self.sharpness)
    }
}
