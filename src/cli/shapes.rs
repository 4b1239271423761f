//! `crease shapes`: the procedural reference meshes the demo samples and evaluates against.

use std::path::PathBuf;

use super::CliError;
use crate::core::shapes;
use crate::io::{self, IoError};

/// Arguments of `crease shapes`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder.
    #[arg(short, long)]
    output: PathBuf,
}

/// Writes cube.obj, sphere.obj and torus.obj into the folder.
pub fn run(a: Args) -> Result<(), CliError> {
    std::fs::create_dir_all(&a.output).map_err(|source| IoError::Write {
        path: a.output.clone(),
        source,
    })?;
    for (name, m) in [
        ("cube", shapes::cube(1.0)),
        ("sphere", shapes::icosphere(1.0, 4)),
        ("torus", shapes::torus(1.0, 0.4, 96, 48)),
    ] {
        let path = a.output.join(format!("{name}.obj"));
        io::write_atomic(&path, io::obj::to_text(&m).as_bytes())?;
        println!("{}", path.display());
    }
    Ok(())
}
