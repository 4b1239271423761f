//! Wavefront OBJ meshes through `tobj` (polygons triangulated, all objects merged).

use std::io::Cursor;

use glam::Vec3;

use crate::mesh::TriMesh;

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
