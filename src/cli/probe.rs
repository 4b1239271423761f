//! `crease probe`: exit 0 if a URL answers 2xx (container health checks).

use super::CliError;

/// Arguments of `crease probe`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// URL to fetch.
    url: String,
}

/// GETs the URL with a 5 s timeout.
pub fn run(a: Args) -> Result<(), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Service(e.to_string()))?;
    let ok = rt.block_on(async {
        let c = reqwest::Client::builder()
            .timeout(std::time::Duration::from_secs(5))
            .build()
            .ok()?;
        c.get(&a.url)
            .send()
            .await
            .ok()
            .map(|r| r.status().is_success())
    });
    if ok != Some(true) {
        return Err(CliError::Service(format!("{} is not healthy", a.url)));
    }
    Ok(())
}
