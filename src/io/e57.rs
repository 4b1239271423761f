//! E57 (ASTM E2807) through the `e57` crate: every scan with its pose applied, merged into one
//! cloud in f64 world coordinates (a [`Georef`] origin at the first point), intensity and RGB
//! scaled to 16 bits as in LAS, and normals from the `nor:` extension.

use std::io::{BufReader, Cursor, Read, Seek};
use std::path::Path;

use e57::{CartesianCoordinate, E57Reader, RecordName};
use glam::{DQuat, DVec3, Vec3};

use crate::core::cloud::{AttrData, Georef, PointCloud};

/// Facts from an E57 file, for `crease info`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct E57Info {
    /// The file's GUID.
    pub guid: String,
    /// One entry per scan.
    pub scans: Vec<ScanInfo>,
}

/// One scan of an E57 file.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ScanInfo {
    /// The scan's name, if any.
    pub name: Option<String>,
    /// Records in the scan (invalid ones included).
    pub records: u64,
    /// True when the scan has a pose (rotation and translation to file coordinates).
    pub has_pose: bool,
    /// True for spherical coordinates (converted to Cartesian on reading).
    pub spherical: bool,
    /// True when it carries intensity.
    pub intensity: bool,
    /// True when it carries colours.
    pub color: bool,
    /// True when it carries `nor:normalX/Y/Z`.
    pub normals: bool,
}

fn e57_err(e: e57::Error) -> String {
    format!("not a valid E57 file: {e}")
}

fn normal_slots(pc: &e57::PointCloud) -> Option<[usize; 3]> {
    let find = |want: &str| {
        pc.prototype
            .iter()
            .position(|r| matches!(&r.name, RecordName::Unknown { name, .. } if name == want))
    };
    Some([find("normalX")?, find("normalY")?, find("normalZ")?])
}

/// An E57 source read one scan at a time.
pub struct E57Chunks<T: Read + Seek> {
    reader: E57Reader<T>,
    scans: Vec<e57::PointCloud>,
    next: usize,
    georef: Option<Georef>,
    columns: Columns,
}

/// The columns every chunk carries: the union over scans, so that chunks concatenate.
#[derive(Debug, Clone, Copy)]
struct Columns {
    intensity: bool,
    color: bool,
    normals: bool,
}

impl E57Chunks<BufReader<std::fs::File>> {
    /// Opens the file at `path`.
    pub fn open(path: &Path) -> Result<Self, String> {
        let f = std::fs::File::open(path).map_err(|e| e.to_string())?;
        Self::new(BufReader::new(f))
    }
}

impl E57Chunks<Cursor<Vec<u8>>> {
    /// Reads from an in-memory file.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, String> {
        Self::new(Cursor::new(bytes))
    }
}

impl<T: Read + Seek> E57Chunks<T> {
    fn new(r: T) -> Result<Self, String> {
        let reader = E57Reader::new(r).map_err(e57_err)?;
        let scans = reader.pointclouds();
        if !scans.iter().any(|s| s.has_cartesian() || s.has_spherical()) {
            return Err("the file has no scan with Cartesian or spherical coordinates".into());
        }
        let columns = Columns {
            intensity: scans.iter().any(|s| s.has_intensity()),
            color: scans.iter().any(|s| s.has_color()),
            normals: scans.iter().any(|s| normal_slots(s).is_some()),
        };
        Ok(Self {
            reader,
            scans,
            next: 0,
            georef: None,
            columns,
        })
    }

    /// The file's facts.
    pub fn info(&self) -> E57Info {
        E57Info {
            guid: self.reader.guid().to_string(),
            scans: self
                .scans
                .iter()
                .map(|s| ScanInfo {
                    name: s.name.clone(),
                    records: s.records,
                    has_pose: s.transform.is_some(),
                    spherical: !s.has_cartesian() && s.has_spherical(),
                    intensity: s.has_intensity(),
                    color: s.has_color(),
                    normals: normal_slots(s).is_some(),
                })
                .collect(),
        }
    }

    /// Records over all scans (invalid ones included).
    pub fn records(&self) -> u64 {
        self.scans.iter().map(|s| s.records).sum()
    }

    /// The next scan as a cloud in the shared georef; `Ok(None)` after the last scan.
    /// Points without a valid Cartesian position are skipped.
    pub fn next_chunk(&mut self) -> Result<Option<PointCloud>, String> {
        let Some(pc) = self.scans.get(self.next).cloned() else {
            return Ok(None);
        };
        let scan = self.next;
        self.next += 1;
        let at = |e: e57::Error| format!("scan {scan}: {}", e57_err(e));
        let mut world: Vec<DVec3> = Vec::new();
        let mut intensity = Vec::new();
        let mut rgb: [Vec<u32>; 3] = Default::default();
        let mut valid = Vec::new();
        let mut it = self.reader.pointcloud_simple(&pc).map_err(at)?;
        it.spherical_to_cartesian(true);
        it.apply_pose(true);
        for p in it.by_ref() {
            let p = p.map_err(at)?;
            let CartesianCoordinate::Valid { x, y, z } = p.cartesian else {
                valid.push(false);
                continue;
            };
            valid.push(true);
            world.push(DVec3::new(x, y, z));
            let to16 = |v: f32| (v.clamp(0.0, 1.0) * 65535.0).round() as u32;
            intensity.push(p.intensity.map_or(0, to16));
            let c = p
                .color
                .map_or([0; 3], |c| [to16(c.red), to16(c.green), to16(c.blue)]);
            for k in 0..3 {
                rgb[k].push(c[k]);
            }
        }
        drop(it);
        let normals = match normal_slots(&pc) {
            Some(slots) => Some(self.normals(&pc, slots, &valid).map_err(at)?),
            None => None,
        };
        let georef = *self.georef.get_or_insert_with(|| Georef {
            origin: world.first().copied().unwrap_or_default().round(),
            quantum: None,
        });
        let mut cloud =
            PointCloud::from_positions(world.iter().map(|w| georef.local(*w)).collect());
        cloud.georef = Some(georef);
        let n = cloud.len();
        if self.columns.normals {
            cloud.normals = Some(normals.unwrap_or_else(|| vec![Vec3::ZERO; n]));
        }
        // Every column has one value per valid point.
        if self.columns.intensity {
            let _ = cloud.set_attribute("intensity", AttrData::U32(intensity));
        }
        if self.columns.color {
            let [r, g, b] = rgb;
            let _ = cloud.set_attribute("red", AttrData::U32(r));
            let _ = cloud.set_attribute("green", AttrData::U32(g));
            let _ = cloud.set_attribute("blue", AttrData::U32(b));
        }
        Ok(Some(cloud))
    }

    /// Reads the scan's normals (raw records) and rotates them by its pose.
    fn normals(
        &mut self,
        pc: &e57::PointCloud,
        slots: [usize; 3],
        valid: &[bool],
    ) -> Result<Vec<Vec3>, e57::Error> {
        let rot = pc.transform.as_ref().map_or(DQuat::IDENTITY, |t| {
            let q = &t.rotation;
            DQuat::from_xyzw(q.x, q.y, q.z, q.w).normalize()
        });
        let mut out = Vec::with_capacity(valid.len());
        let raw = self.reader.pointcloud_raw(pc)?;
        for (values, ok) in raw.zip(valid) {
            let values = values?;
            if !*ok {
                continue;
            }
            let mut n = [0.0; 3];
            for k in 0..3 {
                let dt = &pc.prototype[slots[k]].data_type;
                n[k] = values.get(slots[k]).map_or(Ok(0.0), |v| v.to_f64(dt))?;
            }
            out.push((rot * DVec3::from_array(n)).as_vec3());
        }
        Ok(out)
    }
}

/// Decodes a whole E57 file, all scans merged (unvalidated).
pub fn parse(bytes: &[u8]) -> Result<PointCloud, String> {
    let mut src = E57Chunks::from_bytes(bytes.to_vec())?;
    match PointCloud::gather(|| src.next_chunk())? {
        Some(c) if !c.is_empty() => Ok(c),
        _ => Err("the file holds no valid points".into()),
    }
}
