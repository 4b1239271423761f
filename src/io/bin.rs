//! Headerless little-endian float32 records (`.bin`): xyz, xyzi or xyzn.

use glam::Vec3;

use super::BinLayout;
use crate::core::cloud::{AttrData, PointCloud};

/// Floats per record for `layout`.
pub fn record_floats(layout: BinLayout) -> usize {
    match layout {
        BinLayout::Xyz => 3,
        BinLayout::Xyzi => 4,
        BinLayout::Xyzn => 6,
    }
}

/// Parses `.bin` records; a size that is not a whole number of records is an error.
pub fn parse(bytes: &[u8], layout: BinLayout) -> Result<PointCloud, String> {
    let rec = record_floats(layout) * 4;
    if !bytes.len().is_multiple_of(rec) {
        return Err(format!(
            "size {} bytes is not a whole number of {rec}-byte {layout:?} records; check the layout (--layout, or ?layout= for the service)",
            bytes.len()
        ));
    }
    let n = bytes.len() / rec;
    let f = |c: &[u8], i: usize| {
        f32::from_le_bytes([c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]])
    };
    let mut cloud = PointCloud::from_positions(Vec::with_capacity(n));
    let mut extra = Vec::with_capacity(if layout == BinLayout::Xyz { 0 } else { n });
    for c in bytes.chunks_exact(rec) {
        cloud.positions.push(Vec3::new(f(c, 0), f(c, 1), f(c, 2)));
        match layout {
            BinLayout::Xyz => {}
            BinLayout::Xyzi => extra.push(Vec3::new(f(c, 3), 0.0, 0.0)),
            BinLayout::Xyzn => extra.push(Vec3::new(f(c, 3), f(c, 4), f(c, 5))),
        }
    }
    match layout {
        BinLayout::Xyz => {}
        BinLayout::Xyzi => {
            let i = extra.iter().map(|v| v.x).collect();
            cloud
                .set_attribute("intensity", AttrData::F32(i))
                .map_err(|e| e.to_string())?;
        }
        BinLayout::Xyzn => cloud.normals = Some(extra),
    }
    Ok(cloud)
}

/// Serialises `cloud` as `.bin` records in `layout`.
pub fn to_bytes(cloud: &PointCloud, layout: BinLayout) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(cloud.len() * record_floats(layout) * 4);
    let normals = match layout {
        BinLayout::Xyzn => Some(cloud.normals.as_deref().ok_or(
            "layout xyzn needs normals; compute them with `crease normals` or use --layout xyz",
        )?),
        _ => None,
    };
    let intensity = cloud.attribute("intensity");
    for i in 0..cloud.len() {
        // float32 records hold world coordinates, as precisely as f32 allows.
        let p = match cloud.georef {
            Some(_) => cloud.world(i).as_vec3(),
            None => cloud.positions[i],
        };
        for v in p.to_array() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        match layout {
            BinLayout::Xyz => {}
            BinLayout::Xyzi => {
                let v = intensity.map_or(0.0, |a| a.get_f32(i));
                out.extend_from_slice(&v.to_le_bytes());
            }
            BinLayout::Xyzn => {
                for v in normals.map_or([0.0; 3], |n| n[i].to_array()) {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    Ok(out)
}

/// `.bin` records read in chunks, for files too large to hold whole.
pub struct BinChunks {
    file: std::io::BufReader<std::fs::File>,
    layout: BinLayout,
    total: usize,
    left: usize,
    buf: Vec<u8>,
}

impl BinChunks {
    /// Opens `path`; a size that is not a whole number of records is an error.
    pub fn open(path: &std::path::Path, layout: BinLayout) -> Result<Self, String> {
        let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
        let size = file.metadata().map_err(|e| e.to_string())?.len();
        let rec = (record_floats(layout) * 4) as u64;
        if !size.is_multiple_of(rec) {
            return Err(format!(
                "size {size} bytes is not a whole number of {rec}-byte {layout:?} records; check the layout (--layout, or ?layout= for the service)"
            ));
        }
        Ok(Self {
            file: std::io::BufReader::new(file),
            layout,
            total: (size / rec) as usize,
            left: (size / rec) as usize,
            buf: Vec::new(),
        })
    }

    /// Records in the file.
    pub fn count(&self) -> usize {
        self.total
    }

    /// Whether the records carry normals (layout xyzn).
    pub fn has_normals(&self) -> bool {
        self.layout == BinLayout::Xyzn
    }

    /// The next at most `max` records; `Ok(None)` after the last.
    pub fn next_chunk(&mut self, max: usize) -> Result<Option<PointCloud>, String> {
        use std::io::Read;
        if self.left == 0 {
            return Ok(None);
        }
        let n = self.left.min(max.max(1));
        self.buf.resize(n * record_floats(self.layout) * 4, 0);
        self.file
            .read_exact(&mut self.buf)
            .map_err(|e| format!("records end early: {e}"))?;
        self.left -= n;
        parse(&self.buf, self.layout).map(Some)
    }
}
