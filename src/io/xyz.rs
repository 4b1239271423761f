//! Whitespace-separated text: x y z, optionally nx ny nz, optionally sharpness.

use std::fmt::Write;

use glam::Vec3;

use crate::core::cloud::{AttrData, PointCloud};

/// Parses text with 3, 6 or 7 numbers per line; `#` starts a comment line.
pub fn parse(bytes: &[u8]) -> Result<PointCloud, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut cols = 0usize;
    let mut pos = Vec::new();
    let mut nrm = Vec::new();
    let mut sharp = Vec::new();
    let mut vals = [0f32; 7];
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut k = 0;
        for tok in line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            if k == 7 {
                return Err(format!("line {}: more than 7 columns", ln + 1));
            }
            vals[k] = tok
                .parse()
                .map_err(|_| format!("line {}: '{tok}' is not a number", ln + 1))?;
            k += 1;
        }
        if !matches!(k, 3 | 6 | 7) {
            return Err(format!("line {}: {k} columns; expected 3, 6 or 7", ln + 1));
        }
        if cols == 0 {
            cols = k;
        } else if k != cols {
            return Err(format!(
                "line {}: {k} columns, but earlier lines have {cols}",
                ln + 1
            ));
        }
        pos.push(Vec3::new(vals[0], vals[1], vals[2]));
        if k >= 6 {
            nrm.push(Vec3::new(vals[3], vals[4], vals[5]));
        }
        if k == 7 {
            sharp.push(vals[6]);
        }
    }
    let mut cloud = PointCloud::from_positions(pos);
    if cols >= 6 {
        cloud.normals = Some(nrm);
    }
    if cols == 7 {
        cloud
            .set_attribute("sharpness", AttrData::F32(sharp))
            .map_err(|e| e.to_string())?;
    }
    Ok(cloud)
}

/// Serialises `cloud` as text: 3 columns, 6 with normals, 7 with normals and sharpness.
pub fn to_bytes(cloud: &PointCloud) -> Result<Vec<u8>, String> {
    let sharp = cloud.attribute("sharpness");
    if sharp.is_some() && cloud.normals.is_none() {
        return Err(
            "xyz stores sharpness only after normals; compute normals first or write .ply".into(),
        );
    }
    let mut s = String::with_capacity(cloud.len() * 40);
    for (i, p) in cloud.positions.iter().enumerate() {
        let _ = match cloud.georef {
            Some(g) => {
                let w = g.world(*p);
                write!(s, "{} {} {}", w.x, w.y, w.z)
            }
            None => write!(s, "{} {} {}", p.x, p.y, p.z),
        };
        if let Some(n) = &cloud.normals {
            let _ = write!(s, " {} {} {}", n[i].x, n[i].y, n[i].z);
        }
        if let Some(a) = sharp {
            let _ = write!(s, " {}", a.get_f32(i));
        }
        s.push('\n');
    }
    Ok(s.into_bytes())
}
