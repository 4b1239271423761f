//! The sharpness field over an oriented cloud: what smoothing, segmentation and the edge graph read.

use std::ops::Deref;

use glam::Vec3;

use crate::core::mls::Surface;
use crate::core::spatial::KdTree;
use crate::local::representation::Cloud;

/// An oriented cloud (positions, normals, tree, δ) with its sharpness field: what every
/// kernel reads. Derefs to the [`Cloud`] it extends.
pub struct Field<'a> {
    /// The oriented cloud with its tree and δ.
    pub cloud: Cloud<'a>,
    /// Sharpness in [0,1], one per point.
    pub sharpness: &'a [f32],
}

impl<'a> Field<'a> {
    /// The field `sharpness` over `positions` with their `normals`, `tree` and δ (input units).
    pub fn new(
        positions: &'a [Vec3],
        normals: &'a [Vec3],
        sharpness: &'a [f32],
        tree: &'a KdTree,
        delta: f32,
    ) -> Self {
        Field {
            cloud: Cloud {
                positions,
                normals,
                tree,
                delta,
            },
            sharpness,
        }
    }

    /// The MLS proxy surface (r = 3δ) that interpolates sharpness.
    pub fn surface(&self) -> Surface<'a> {
        self.cloud.surface().with_attribute(self.sharpness)
    }
}

impl<'a> Deref for Field<'a> {
    type Target = Cloud<'a>;

    fn deref(&self) -> &Cloud<'a> {
        &self.cloud
    }
}
