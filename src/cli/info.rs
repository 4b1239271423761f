//! `crease info`: point count, attributes, bounding box and δ.

use std::path::PathBuf;

use serde_json::json;

use super::{CliError, InputArgs};
use crate::core::spatial::{delta, KdTree};

/// Arguments of `crease info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud (.ply, .bin, .xyz) or mesh.
    input: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    read: InputArgs,
}

/// Prints the facts of the input cloud.
pub fn run(a: Args) -> Result<(), CliError> {
    let cloud = a.read.read(&a.input)?;
    let tree = KdTree::new(&cloud.positions);
    let d = delta(&cloud.positions, &tree);
    let (lo, hi) = cloud.bbox().unwrap_or_default();
    let mut attrs: Vec<String> = Vec::new();
    if cloud.normals.is_some() {
        attrs.extend(["nx", "ny", "nz"].map(String::from));
    }
    attrs.extend(cloud.attributes.iter().map(|a| a.name.clone()));
    if a.json {
        let v = json!({
            "points": cloud.len(),
            "attributes": attrs,
            "normals": cloud.normals.is_some(),
            "bbox": {"min": lo.to_array(), "max": hi.to_array()},
            "delta": d,
        });
        println!("{v}");
    } else {
        println!("file:       {}", a.input.display());
        println!("points:     {}", cloud.len());
        println!(
            "attributes: {}",
            if attrs.is_empty() {
                "(none)".into()
            } else {
                attrs.join(" ")
            }
        );
        println!("bbox:       {:?} .. {:?}", lo.to_array(), hi.to_array());
        println!("delta:      {d}");
    }
    Ok(())
}
