//! Writes the procedural test meshes (cube, sphere, torus) as OBJ files into a folder.
//! Usage: cargo run --release --example shapes -- DIR

use std::fmt::Write;

use crease::mesh::TriMesh;
use crease::shapes;

fn obj(m: &TriMesh) -> String {
    let mut s = String::new();
    for v in &m.vertices {
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for f in &m.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s
}

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| ".".into());
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("error: cannot create {dir}: {e}");
        std::process::exit(2);
    }
    for (name, m) in [
        ("cube", shapes::cube(1.0)),
        ("sphere", shapes::icosphere(1.0, 4)),
        ("torus", shapes::torus(1.0, 0.4, 96, 48)),
    ] {
        let path = format!("{dir}/{name}.obj");
        if let Err(e) = std::fs::write(&path, obj(&m)) {
            eprintln!("error: cannot write {path}: {e}");
            std::process::exit(2);
        }
        println!("{path}");
    }
}
