//! Wavefront OBJ meshes: read through `tobj` (polygons triangulated, all objects merged),
//! written as `v` and `f` lines.

use std::fmt::Write;
use std::io::Cursor;

use glam::Vec3;

use crate::core::mesh::TriMesh;

/// Parses OBJ text into one triangle mesh.
pub fn parse(bytes: &[u8]) -> Result<TriMesh, String> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj_buf(&mut Cursor::new(bytes), &opts, |_| {
        Err(tobj::LoadError::MaterialParseError)
    })
    .map_err(|e| format!("invalid OBJ: {e}"))?;
    let mut mesh = TriMesh::default();
    for m in models {
        let base = mesh.vertices.len() as u32;
        let p = &m.mesh.positions;
        mesh.vertices
            .extend(p.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        mesh.faces.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
    }
    Ok(mesh)
}

/// OBJ text of `mesh`: `v` lines, then one `f` line per triangle (1-based).
pub fn to_text(mesh: &TriMesh) -> String {
    let mut s = String::new();
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn written_obj_reads_back_as_the_same_mesh() {
        let m = crate::core::shapes::torus(1.0, 0.4, 12, 8);
        let back = super::parse(super::to_text(&m).as_bytes()).unwrap();
        // tobj renumbers the vertices; the triangles' corners must be the same points.
        let corners = |t: &crate::core::mesh::TriMesh| -> Vec<[glam::Vec3; 3]> {
            t.faces
                .iter()
                .map(|f| f.map(|i| t.vertices[i as usize]))
                .collect()
        };
        assert_eq!(back.faces.len(), m.faces.len());
        assert_eq!(corners(&back), corners(&m));
    }
}
