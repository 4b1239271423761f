//! Edge-graph writers: PLY with `vertex` and `edge` elements, OBJ with `l` polylines.

use std::fmt::Write;

use glam::Vec3;

/// The arrays of an edge graph that the writers read.
pub struct GraphView<'a> {
    /// Vertex positions.
    pub points: &'a [Vec3],
    /// Vertex normals.
    pub normals: &'a [Vec3],
    /// Whether each vertex is a corner.
    pub corner: &'a [bool],
    /// Segments as vertex-index pairs.
    pub edges: &'a [[u32; 2]],
}

/// PLY bytes: `vertex` (x y z nx ny nz corner) and `edge` (vertex1 vertex2).
pub fn to_ply(g: &GraphView, ascii: bool) -> Vec<u8> {
    use ply_rs_bw::ply::ScalarType::{Float, Int, UChar};
    let vertex = [
        ("x", Float),
        ("y", Float),
        ("z", Float),
        ("nx", Float),
        ("ny", Float),
        ("nz", Float),
        ("corner", UChar),
    ];
    let edge = [("vertex1", Int), ("vertex2", Int)];
    let mut out = Vec::new();
    super::ply::write_header(
        &mut out,
        ascii,
        "edge graph written by crease",
        &[
            ("vertex", g.points.len(), &vertex),
            ("edge", g.edges.len(), &edge),
        ],
    );
    for i in 0..g.points.len() {
        let (p, n, c) = (g.points[i], g.normals[i], g.corner[i] as u8);
        if ascii {
            out.extend_from_slice(
                format!("{} {} {} {} {} {} {c}\n", p.x, p.y, p.z, n.x, n.y, n.z).as_bytes(),
            );
        } else {
            for x in p.to_array().into_iter().chain(n.to_array()) {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out.push(c);
        }
    }
    for &[a, b] in g.edges {
        if ascii {
            out.extend_from_slice(format!("{a} {b}\n").as_bytes());
        } else {
            out.extend_from_slice(&(a as i32).to_le_bytes());
            out.extend_from_slice(&(b as i32).to_le_bytes());
        }
    }
    out
}

/// OBJ text: `v` lines, then one `l` polyline per chain of vertex indices.
pub fn to_obj(g: &GraphView, chains: &[Vec<u32>]) -> String {
    let mut s = String::from("# edge graph written by crease\n");
    for p in g.points {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for p in g.normals {
        let _ = writeln!(s, "vn {} {} {}", p.x, p.y, p.z);
    }
    for run in chains {
        s += "l";
        for v in run {
            let _ = write!(s, " {}", v + 1);
        }
        s.push('\n');
    }
    s
}
