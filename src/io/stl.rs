//! STL meshes (ASCII and binary) through `stl_io`, with the binary count checked first.

use std::io::Cursor;

use glam::Vec3;

use crate::core::mesh::TriMesh;

/// Parses ASCII or binary STL; identical vertices are merged by `stl_io`.
pub fn parse(bytes: &[u8]) -> Result<TriMesh, String> {
    let binary_size = |b: &[u8]| {
        (b.len() >= 84).then(|| 84 + 50 * u32::from_le_bytes([b[80], b[81], b[82], b[83]]) as u64)
    };
    let exact_binary = binary_size(bytes) == Some(bytes.len() as u64);
    let starts_solid = bytes
        .iter()
        .skip_while(|c| c.is_ascii_whitespace())
        .take(5)
        .eq(b"solid".iter());
    if !starts_solid || exact_binary {
        match binary_size(bytes) {
            None => {
                return Err(format!(
                    "{} bytes is too short for binary STL (84-byte header)",
                    bytes.len()
                ))
            }
            Some(need) if need > bytes.len() as u64 => {
                return Err(format!(
                    "binary STL announces {} triangles ({need} bytes) but the file has {} bytes",
                    (need - 84) / 50,
                    bytes.len()
                ))
            }
            _ => {}
        }
    }
    let m = stl_io::read_stl(&mut Cursor::new(bytes)).map_err(|e| format!("invalid STL: {e}"))?;
    Ok(TriMesh {
        vertices: m
            .vertices
            .iter()
            .map(|v| Vec3::new(v[0], v[1], v[2]))
            .collect(),
        faces: m
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
    })
}
