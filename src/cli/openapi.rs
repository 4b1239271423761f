//! `crease openapi`: the service's OpenAPI document (regenerates openapi/openapi.json).

use std::path::PathBuf;

use super::CliError;
use crate::io::IoError;

/// Arguments of `crease openapi`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output file; stdout if absent.
    #[arg(short, long)]
    output: Option<PathBuf>,
}

/// Writes the document to the file, or prints it.
pub fn run(a: Args) -> Result<(), CliError> {
    match a.output {
        Some(p) => crate::service::write_openapi(&p).map_err(|source| IoError::Write {
            path: p.clone(),
            source,
        })?,
        None => println!(
            "{}",
            crate::service::openapi()
                .to_pretty_json()
                .unwrap_or_default()
        ),
    }
    Ok(())
}
