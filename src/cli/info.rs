//! `crease info`: point count, attributes, bounding box and δ, plus the header facts of LAS/LAZ
//! and E57 files; streams those in chunks, so any size runs in bounded memory.

use std::path::PathBuf;

use glam::DVec3;
use serde_json::json;

use super::{CliError, InputArgs};
use crate::core::progress::Progress;
use crate::core::spatial::DeltaSample;
use crate::io::stream::{HeaderFacts, Source};

/// Points kept for δ: a seeded uniform subsample beyond this many points.
const DELTA_SAMPLE: usize = 200_000;

/// Arguments of `crease info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud (.ply, .bin, .xyz, .las, .laz, .e57) or mesh.
    input: PathBuf,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    read: InputArgs,
}

/// What one pass over the chunks gathers.
struct Facts {
    points: u64,
    attrs: Vec<String>,
    normals: bool,
    lo: DVec3,
    hi: DVec3,
    georef: Option<DVec3>,
    sample: DeltaSample,
}

fn gather(src: &mut Source, progress: &Progress) -> Result<Facts, CliError> {
    let announced = src.announced().unwrap_or(0).max(1) as f32;
    let mut f = Facts {
        points: 0,
        attrs: Vec::new(),
        normals: false,
        lo: DVec3::INFINITY,
        hi: DVec3::NEG_INFINITY,
        georef: None,
        sample: DeltaSample::new(DELTA_SAMPLE),
    };
    while let Some(chunk) = src.next_chunk()? {
        if f.points == 0 {
            f.normals = chunk.normals.is_some();
            if f.normals {
                f.attrs.extend(["nx", "ny", "nz"].map(String::from));
            }
            f.attrs
                .extend(chunk.attributes.iter().map(|a| a.name.clone()));
            f.georef = chunk.georef.map(|g| g.origin);
        }
        for (i, p) in chunk.positions.iter().enumerate() {
            let w = chunk.world(i);
            f.lo = f.lo.min(w);
            f.hi = f.hi.max(w);
            f.sample.push(*p);
        }
        f.points += chunk.len() as u64;
        progress.report("reading", f.points as f32 / announced);
    }
    progress.report("reading", 1.0);
    Ok(f)
}

/// Prints the facts of the input cloud.
pub fn run(a: Args, progress: &Progress) -> Result<(), CliError> {
    let mut src = Source::open(&a.input, &a.read.read_options())?;
    let header = src.header();
    let f = gather(&mut src, progress)?;
    let d = f.sample.delta();
    let sampled = f.sample.is_partial();
    let (lo, hi): (serde_json::Value, serde_json::Value) = match f.georef {
        Some(_) => (json!(f.lo.to_array()), json!(f.hi.to_array())),
        // Clouds in f32 print their bounds as f32.
        None if f.points > 0 => (
            json!(f.lo.as_vec3().to_array()),
            json!(f.hi.as_vec3().to_array()),
        ),
        None => (json!([0.0, 0.0, 0.0]), json!([0.0, 0.0, 0.0])),
    };
    if a.json {
        let mut v = json!({
            "points": f.points,
            "attributes": f.attrs,
            "normals": f.normals,
            "bbox": {"min": lo, "max": hi},
            "delta": d,
        });
        if sampled {
            v["delta_sample"] = json!(f.sample.len());
        }
        if let Some(o) = f.georef {
            v["origin"] = json!(o.to_array());
        }
        if let Some(h) = &header {
            v["header"] = serde_json::to_value(h).unwrap_or_default();
        }
        println!("{v}");
        return Ok(());
    }
    println!("file:       {}", a.input.display());
    println!("points:     {}", f.points);
    println!(
        "attributes: {}",
        if f.attrs.is_empty() {
            "(none)".into()
        } else {
            f.attrs.join(" ")
        }
    );
    let txt = |v: DVec3| match f.georef {
        Some(_) => format!("{:?}", v.to_array()),
        None if f.points > 0 => format!("{:?}", v.as_vec3().to_array()),
        None => format!("{:?}", [0.0f32; 3]),
    };
    println!("bbox:       {} .. {}", txt(f.lo), txt(f.hi));
    if sampled {
        println!(
            "delta:      {d} (from a seeded subsample of {} points)",
            f.sample.len()
        );
    } else {
        println!("delta:      {d}");
    }
    match header {
        Some(HeaderFacts::Las(h)) => {
            println!(
                "las:        version {}, point format {}{}, {} points announced, {} VLRs",
                h.version,
                h.point_format,
                if h.compressed { " (LAZ)" } else { "" },
                h.points,
                h.vlrs
            );
            println!("scale:      {:?}", h.scale);
            if !h.exact {
                println!(
                    "precision:  the extent spans over 2^24 grid steps; points are kept to f32 \
                     precision of the extent, not exactly on the grid"
                );
            }
            println!("offset:     {:?}", h.offset);
            if !h.extra_bytes.is_empty() {
                println!("extra:      {}", h.extra_bytes.join(" "));
            }
            if !h.generating_software.is_empty() {
                println!("software:   {}", h.generating_software);
            }
        }
        Some(HeaderFacts::E57(e)) => {
            println!("e57:        {} scans, guid {}", e.scans.len(), e.guid);
            for (k, s) in e.scans.iter().enumerate() {
                println!(
                    "  scan {k}:   {} records{}{}{}{}{}",
                    s.records,
                    s.name
                        .as_ref()
                        .map_or(String::new(), |n| format!(", '{n}'")),
                    if s.has_pose { ", posed" } else { "" },
                    if s.spherical { ", spherical" } else { "" },
                    if s.intensity { ", intensity" } else { "" },
                    if s.color { ", colour" } else { "" },
                )
            }
        }
        None => {}
    }
    Ok(())
}
