//! Triangle meshes and their BVH (parry3d): two-sided ray casts and closest points.

use glam::Vec3;
use parry3d::query::Ray;
use parry3d::shape::{CompositeShapeRef, TriMesh as ParryMesh};
use thiserror::Error;

/// Errors from building a mesh index.
#[derive(Debug, Error)]
pub enum MeshError {
    /// The mesh has no usable triangles.
    #[error("the mesh has no non-degenerate triangles; check the file's faces")]
    Empty,
    /// parry3d rejected the mesh.
    #[error("cannot index the mesh: {0}")]
    Index(String),
}

/// An indexed triangle mesh (counter-clockwise faces seen from outside).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<Vec3>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Checks that faces index existing vertices and that coordinates are finite.
    pub fn check(&self) -> Result<(), String> {
        let n = self.vertices.len() as u32;
        if let Some((i, f)) = self
            .faces
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|v| *v >= n))
        {
            return Err(format!(
                "face {i} uses vertex {:?}, but there are only {n} vertices",
                f
            ));
        }
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(format!("vertex {i} has a non-finite coordinate"));
        }
        if self.faces.is_empty() {
            return Err("the mesh has no faces".into());
        }
        Ok(())
    }

    /// The three corners of face `f`.
    pub fn corners(&self, f: usize) -> [Vec3; 3] {
        self.faces[f].map(|i| self.vertices[i as usize])
    }

    /// Unit normal of face `f` (zero for a degenerate face).
    pub fn face_normal(&self, f: usize) -> Vec3 {
        let [a, b, c] = self.corners(f);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// Area of face `f`.
    pub fn face_area(&self, f: usize) -> f32 {
        let [a, b, c] = self.corners(f);
        0.5 * (b - a).cross(c - a).length()
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| self.face_area(f) as f64)
            .sum()
    }

    /// Length of the bounding-box diagonal.
    pub fn diagonal(&self) -> f32 {
        crate::core::cloud::bbox(&self.vertices).map_or(0.0, |(lo, hi)| (hi - lo).length())
    }
}

/// A ray hit: distance along the ray, triangle id and barycentric coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Signed distance from the ray origin along the given direction.
    pub t: f32,
    /// Index of the hit triangle in [`TriMesh::faces`].
    pub face: u32,
    /// Barycentric weights of the hit point for the triangle's three corners.
    pub bary: [f32; 3],
}

/// Closest point on the mesh to a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// The closest surface point.
    pub point: Vec3,
    /// Its distance to the query.
    pub distance: f32,
    /// The triangle it lies on.
    pub face: u32,
}

/// A BVH over a mesh's triangles for ray casts and closest-point queries.
pub struct MeshIndex {
    mesh: TriMesh,
    bvh: ParryMesh,
    /// Mesh face index of each triangle kept in the BVH (degenerate faces are dropped).
    face_of: Vec<u32>,
}

impl MeshIndex {
    /// Builds the BVH; degenerate triangles are left out.
    pub fn new(mesh: TriMesh) -> Result<Self, MeshError> {
        let face_of: Vec<u32> = (0..mesh.faces.len() as u32)
            .filter(|&f| mesh.face_area(f as usize) > 0.0)
            .collect();
        if face_of.is_empty() {
            return Err(MeshError::Empty);
        }
        let idx = face_of.iter().map(|&f| mesh.faces[f as usize]).collect();
        let bvh = ParryMesh::new(mesh.vertices.clone(), idx)
            .map_err(|e| MeshError::Index(e.to_string()))?;
        Ok(Self { mesh, bvh, face_of })
    }

    /// The indexed mesh.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    fn bary(&self, face: u32, p: Vec3) -> [f32; 3] {
        let [a, b, c] = self.mesh.corners(face as usize);
        let (v0, v1, v2) = (b - a, c - a, p - a);
        let (d00, d01, d11) = (v0.dot(v0), v0.dot(v1), v1.dot(v1));
        let (d20, d21) = (v2.dot(v0), v2.dot(v1));
        let den = d00 * d11 - d01 * d01;
        if den <= 0.0 {
            return [1.0, 0.0, 0.0];
        }
        let v = (d11 * d20 - d01 * d21) / den;
        let w = (d00 * d21 - d01 * d20) / den;
        [1.0 - v - w, v, w]
    }

    fn cast(&self, origin: Vec3, dir: Vec3, max_t: f32) -> Option<(f32, u32)> {
        CompositeShapeRef(&self.bvh)
            .cast_local_ray_and_get_normal(&Ray::new(origin, dir), max_t, false)
            .map(|(id, hit)| (hit.time_of_impact, self.face_of[id as usize]))
    }

    /// Casts rays both ways along unit `dir` from `origin` and returns the nearer hit within
    /// `max_t`; `t` is negative for a hit behind the origin.
    pub fn raycast_two_sided(&self, origin: Vec3, dir: Vec3, max_t: f32) -> Option<Hit> {
        let fwd = self.cast(origin, dir, max_t);
        let back = self
            .cast(origin, -dir, fwd.map_or(max_t, |f| f.0))
            .map(|(t, f)| (-t, f));
        let (t, face) = match (fwd, back) {
            (Some(f), Some(b)) if -b.0 < f.0 => b,
            (Some(f), _) => f,
            (None, b) => b?,
        };
        Some(Hit {
            t,
            face,
            bary: self.bary(face, origin + dir * t),
        })
    }

    /// The closest point on the mesh to `p`.
    pub fn closest(&self, p: Vec3) -> Closest {
        match CompositeShapeRef(&self.bvh).project_local_point(p, f32::MAX, false) {
            Some((id, proj)) => Closest {
                point: proj.point,
                distance: proj.point.distance(p),
                face: self.face_of[id as usize],
            },
            // Only a non-finite query has no answer.
            None => Closest {
                point: p,
                distance: f32::INFINITY,
                face: 0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::shapes;

    #[test]
    fn two_sided_ray_hits_a_cube_from_inside_and_outside() {
        let idx = MeshIndex::new(shapes::cube(1.0)).unwrap();
        let h = idx
            .raycast_two_sided(Vec3::new(0.1, 0.2, 0.3), Vec3::Z, 10.0)
            .unwrap();
        assert!((h.t - 0.7).abs() < 1e-5, "{h:?}");
        let h = idx
            .raycast_two_sided(Vec3::new(0.1, 0.2, -0.9), Vec3::Z, 10.0)
            .unwrap();
        assert!((h.t + 0.1).abs() < 1e-5, "{h:?}");
        let p = Vec3::new(0.1, 0.2, -0.9) + Vec3::Z * h.t;
        let [a, b, c] = idx.mesh().corners(h.face as usize);
        let q = a * h.bary[0] + b * h.bary[1] + c * h.bary[2];
        assert!(p.distance(q) < 1e-5);
        assert!(h.bary.iter().all(|w| (-1e-5..=1.0 + 1e-5).contains(w)));
        assert!(idx
            .raycast_two_sided(Vec3::new(5.0, 5.0, 0.0), Vec3::Z, 10.0)
            .is_none());
    }

    #[test]
    fn closest_point_on_a_sphere_is_radial() {
        let idx = MeshIndex::new(shapes::icosphere(1.0, 4)).unwrap();
        let c = idx.closest(Vec3::new(0.0, 2.0, 0.0));
        assert!((c.distance - 1.0).abs() < 0.01);
        assert!(c.point.normalize().dot(Vec3::Y) > 0.999);
    }
}
