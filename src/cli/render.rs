//! `crease render`: a PNG picture of a cloud coloured by sharpness, patch, edge, normal,
//! height or distance to a reference mesh.

use std::path::PathBuf;

use rayon::prelude::*;

use super::{CliError, InputArgs};
use crate::core::mesh::MeshIndex;
use crate::core::progress::Progress;
use crate::io;
use crate::render::{self, picture::auto_coloring, Coloring, RenderOptions, View};

/// Arguments of `crease render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud.
    input: PathBuf,
    /// Output picture (.png).
    #[arg(short, long)]
    output: PathBuf,
    /// What colours the points (default: sharpness, else patch, else edge, else normal,
    /// else height, whichever the cloud has first).
    #[arg(long, value_enum)]
    color: Option<Coloring>,
    /// Where the camera looks from (z is up).
    #[arg(long, value_enum, default_value_t = View::Iso)]
    view: View,
    /// Picture size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "1024x768", value_parser = parse_size)]
    size: (u32, u32),
    /// Reference mesh, for --color d2m.
    #[arg(long)]
    reference: Option<PathBuf>,
    #[command(flatten)]
    read: InputArgs,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT, e.g. 1024x768"))?;
    let num = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|_| format!("'{s}' is not WIDTHxHEIGHT, e.g. 1024x768"))
    };
    Ok((num(w)?, num(h)?))
}

/// Renders the input to the output PNG.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    if !a
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Err(CliError::Usage(format!(
            "{}: pictures are written as .png",
            a.output.display()
        )));
    }
    let cloud = a.read.read(&a.input)?;
    let color = a.color.unwrap_or_else(|| auto_coloring(&cloud));
    let d2m = match (&a.reference, color) {
        (Some(r), _) => {
            let m = io::read_mesh(r)?;
            let idx = MeshIndex::new(m).map_err(|source| CliError::Mesh {
                path: r.clone(),
                source,
            })?;
            progress.report("distances", 0.0);
            // The mesh is in world coordinates.
            let d: Vec<f32> = (0..cloud.len())
                .into_par_iter()
                .map(|i| idx.closest(cloud.world(i).as_vec3()).distance)
                .collect();
            progress.report("distances", 1.0);
            Some(d)
        }
        (None, Coloring::D2m) => {
            return Err(CliError::Usage(
                "--color d2m needs a reference mesh: pass --reference MESH".into(),
            ))
        }
        (None, _) => None,
    };
    let opts = RenderOptions {
        color,
        view: a.view,
        width: a.size.0,
        height: a.size.1,
    };
    progress.report("rendering", 0.0);
    let png = render::render(&cloud, &opts, d2m.as_deref())
        .map_err(|e| CliError::Usage(format!("{}: {e}", a.input.display())))?;
    io::write_atomic(&a.output, &png)?;
    progress.report("rendering", 1.0);
    Ok(())
}
