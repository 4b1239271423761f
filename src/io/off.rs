//! Object File Format meshes (OFF, with optional colour/normal prefixes ignored).

use glam::Vec3;

use crate::core::mesh::TriMesh;

/// Parses OFF text; polygons are fanned into triangles.
pub fn parse(bytes: &[u8]) -> Result<TriMesh, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut toks = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(str::split_whitespace);
    let magic = toks
        .next()
        .ok_or("empty file; an OFF file starts with 'OFF'")?;
    if !magic.ends_with("OFF") {
        return Err(format!(
            "starts with '{magic}'; an OFF file starts with 'OFF'"
        ));
    }
    let mut num = |what: &str| -> Result<f64, String> {
        let t = toks
            .next()
            .ok_or_else(|| format!("file ends before {what}"))?;
        t.parse::<f64>()
            .map_err(|_| format!("'{t}' is not a number ({what})"))
    };
    let nv = num("the vertex count")?;
    let nf = num("the face count")?;
    num("the edge count")?;
    let words = bytes.len() as f64 / 2.0;
    if !(0.0..=words).contains(&nv) || !(0.0..=words).contains(&nf) {
        return Err(format!(
            "counts {nv} vertices / {nf} faces do not fit in {} bytes",
            bytes.len()
        ));
    }
    let (nv, nf) = (nv as usize, nf as usize);
    let mut mesh = TriMesh {
        vertices: Vec::with_capacity(nv),
        faces: Vec::with_capacity(nf),
    };
    for _ in 0..nv {
        let v = Vec3::new(
            num("a vertex")? as f32,
            num("a vertex")? as f32,
            num("a vertex")? as f32,
        );
        mesh.vertices.push(v);
    }
    let mut idx = Vec::new();
    for _ in 0..nf {
        let k = num("a face size")?;
        if !(3.0..=1e6).contains(&k) {
            return Err(format!("face with {k} vertices; faces need at least 3"));
        }
        idx.clear();
        for _ in 0..k as usize {
            let i = num("a face index")?;
            if i < 0.0 || i >= nv as f64 {
                return Err(format!("face index {i} is out of range (0..{nv})"));
            }
            idx.push(i as u32);
        }
        for w in 1..idx.len() - 1 {
            mesh.faces.push([idx[0], idx[w], idx[w + 1]]);
        }
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_a_quad_with_comments() {
        let m = super::parse(b"OFF\n# c\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n").unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert!(super::parse(b"OFF\n1 1 0\n0 0 0\n3 0 1 2\n").is_err());
        assert!(super::parse(b"OFF\n99999999 0 0\n").is_err());
    }
}
