//! LAS and LAZ through the `las` crate: coordinates kept exact in f64 (a [`Georef`] origin plus
//! f32 offsets, snapped back onto the file's grid on output), intensity, RGB and
//! classification as columns, normals and crease's own columns as LAS 1.4 extra bytes, and
//! chunked reading and writing so that files of any size stream in bounded memory.

use std::io::{BufReader, BufWriter, Cursor, Seek, Write};
use std::path::Path;

use glam::{DVec3, Vec3};
use las::point::{Classification, Format};
use las::{
    Builder, Color, Header, LazParallelism, Point, PointData, PointDataBuilder, Reader,
    ReaderOptions, Transform, Vlr,
};

use super::extra_bytes::{self, ExtraField, ExtraType};
use crate::core::cloud::{AttrData, Georef, PointCloud, Quantum};

/// Points decoded per chunk: the LAZ chunk size, so the decompressor stays in its fast path.
pub const CHUNK: u64 = 500_000;

/// Most bytes of records decoded per chunk.
const CHUNK_BYTES: u64 = 64 << 20;

/// Columns that map onto standard LAS fields rather than extra bytes.
const STANDARD: [&str; 5] = ["intensity", "classification", "red", "green", "blue"];

/// Facts from a LAS/LAZ header, for `crease info`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LasInfo {
    /// LAS version, e.g. "1.4".
    pub version: String,
    /// Point data record format (0–10).
    pub point_format: u8,
    /// True for LAZ.
    pub compressed: bool,
    /// Point count announced by the header.
    pub points: u64,
    /// Coordinate scale per axis.
    pub scale: [f64; 3],
    /// Coordinate offset per axis.
    pub offset: [f64; 3],
    /// Header bounds (min, max) in world units.
    pub bounds: [[f64; 3]; 2],
    /// Names of the extra-bytes fields.
    pub extra_bytes: Vec<String>,
    /// Number of VLRs and EVLRs.
    pub vlrs: usize,
    /// The header's generating-software string.
    pub generating_software: String,
    /// True when every point's f32 offset from the origin is exact to the grid (the
    /// half-extent is under 2²³ grid steps on every axis).
    pub exact: bool,
}

fn las_err(e: las::Error) -> String {
    let s = e.to_string();
    let s = s.lines().next().unwrap_or("").to_string();
    format!("not a valid LAS/LAZ file: {s}")
}

thread_local! {
    static DECODING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs the LAZ decoder, turning a panic on damaged data (laz-rs asserts on some corrupt
/// streams) into an error; the panic message is kept off stderr.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !DECODING.with(|d| d.get()) {
                previous(info)
            }
        }));
    });
    DECODING.with(|d| d.set(true));
    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    DECODING.with(|d| d.set(false));
    out.map_err(|_| "the LAZ decoder failed on damaged data; the file is corrupt".to_string())
}

fn read_at<R: std::io::Read + Seek>(
    r: &mut R,
    at: std::io::SeekFrom,
    buf: &mut [u8],
) -> Option<()> {
    r.seek(at).ok()?;
    r.read_exact(buf).ok()
}

/// Refuses sizes the header announces that the file cannot hold, before the `las` crate or the
/// LAZ decoder allocates them: a damaged size otherwise aborts the process, which no
/// `catch_unwind` can turn into an error.
fn check_announced_sizes<R: std::io::Read + Seek>(r: &mut R) -> Result<(), String> {
    let out = check_evlr(r).and_then(|()| check_chunk_table(r));
    let _ = r.seek(std::io::SeekFrom::Start(0));
    out
}

/// Refuses a LAS 1.4 extended VLR whose 64-bit record length runs past the end of the file
/// (the `las` crate allocates the announced length before reading it).
fn check_evlr<R: std::io::Read + Seek>(r: &mut R) -> Result<(), String> {
    use std::io::SeekFrom;
    let len = r.seek(SeekFrom::End(0)).unwrap_or(0);
    let (mut head, mut w8, mut w4) = ([0u8; 26], [0u8; 8], [0u8; 4]);
    // Magic at 0, version at 24; LAS 1.4 puts the first EVLR's offset at 235 and the count at 243.
    if read_at(r, SeekFrom::Start(0), &mut head).is_none()
        || &head[..4] != b"LASF"
        || (head[24], head[25]) < (1, 4)
        || read_at(r, SeekFrom::Start(235), &mut w8).is_none()
        || read_at(r, SeekFrom::Start(243), &mut w4).is_none()
    {
        return Ok(());
    }
    let (start, count) = (u64::from_le_bytes(w8), u32::from_le_bytes(w4));
    if start == 0 || count == 0 {
        return Ok(());
    }
    // An EVLR header is 60 bytes; its record length is the u64 at byte 20.
    let record = start
        .checked_add(20)
        .and_then(|at| read_at(r, SeekFrom::Start(at), &mut w8))
        .map(|()| u64::from_le_bytes(w8));
    match record {
        Some(n) if start.saturating_add(60).saturating_add(n) <= len => Ok(()),
        Some(n) => Err(format!(
            "the header's first extended VLR, at byte {start}, announces {n} bytes of data, more \
             than the {len}-byte file holds; the file is truncated or damaged"
        )),
        None => Err(format!(
            "the header puts its first extended VLR at byte {start}, past the end of the \
             {len}-byte file; the file is truncated or damaged"
        )),
    }
}

/// Refuses a LAZ chunk table that announces more chunks than the file could hold, before the
/// decoder allocates that many entries.
fn check_chunk_table<R: std::io::Read + Seek>(r: &mut R) -> Result<(), String> {
    use std::io::SeekFrom;
    let len = r.seek(SeekFrom::End(0)).unwrap_or(0);
    let mut magic = [0u8; 4];
    let mut w4 = [0u8; 4];
    let mut w8 = [0u8; 8];
    let mut fmt = [0u8; 1];
    let ok = read_at(r, SeekFrom::Start(0), &mut magic).is_some()
        && read_at(r, SeekFrom::Start(104), &mut fmt).is_some();
    // Bit 7 of the point format marks LAZ; anything else is left to the LAS reader.
    if !ok || &magic != b"LASF" || fmt[0] & 0x80 == 0 {
        return Ok(());
    }
    let table = (|| {
        read_at(r, SeekFrom::Start(96), &mut w4)?;
        read_at(r, SeekFrom::Start(u32::from_le_bytes(w4) as u64), &mut w8)?;
        let mut at = i64::from_le_bytes(w8);
        if at == -1 {
            read_at(r, SeekFrom::End(-8), &mut w8)?;
            at = i64::from_le_bytes(w8);
        }
        read_at(r, SeekFrom::Start(u64::try_from(at).ok()? + 4), &mut w4)?;
        Some(u32::from_le_bytes(w4) as u64)
    })();
    match table {
        // Every chunk holds at least one raw first point of 20 bytes or more.
        Some(chunks) if chunks > len / 20 + 1 => Err(format!(
            "the LAZ chunk table announces {chunks} chunks, more than a {len}-byte file can hold; \
             the file is damaged"
        )),
        _ => Ok(()),
    }
}

fn options() -> ReaderOptions {
    ReaderOptions::default().with_laz_parallelism(LazParallelism::No)
}

/// A LAS/LAZ source read in chunks of at most [`CHUNK`] points.
pub struct LasChunks {
    reader: Reader,
    header: Header,
    georef: Option<Georef>,
    fields: Vec<ExtraField>,
    normals: Option<[usize; 3]>,
    buf: PointData,
    read: u64,
}

impl LasChunks {
    /// Opens the file at `path` and reads its header.
    pub fn open(path: &Path) -> Result<Self, String> {
        let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
        check_announced_sizes(&mut f)?;
        Self::new(guarded(|| Reader::with_options(BufReader::new(f), options()))?.map_err(las_err)?)
    }

    /// Reads from an in-memory file.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, String> {
        let mut c = Cursor::new(bytes);
        check_announced_sizes(&mut c)?;
        let bytes = c.into_inner();
        Self::new(
            guarded(|| Reader::with_options(Cursor::new(bytes), options()))?.map_err(las_err)?,
        )
    }

    fn new(reader: Reader) -> Result<Self, String> {
        let header = reader.header().clone();
        let extra = header.point_format().extra_bytes as usize;
        let mut fields = Vec::new();
        if let Some(v) = header
            .all_vlrs()
            .find(|v| v.user_id == extra_bytes::USER_ID && v.record_id == extra_bytes::RECORD_ID)
        {
            fields = extra_bytes::parse(&v.data, extra)?;
        }
        let find = |names: [&str; 2]| fields.iter().position(|f| names.contains(&f.name.as_str()));
        let normals = match (
            find(["nx", "normal_x"]),
            find(["ny", "normal_y"]),
            find(["nz", "normal_z"]),
        ) {
            (Some(a), Some(b), Some(c)) => Some([a, b, c]),
            _ => None,
        };
        let t = header.transforms();
        let quantum = Quantum {
            scale: DVec3::new(t.x.scale, t.y.scale, t.z.scale),
            offset: DVec3::new(t.x.offset, t.y.offset, t.z.offset),
        };
        if !(quantum.scale.is_finite() && quantum.scale.cmpgt(DVec3::ZERO).all()) {
            return Err(format!(
                "the header's coordinate scale {:?} is not positive; the header is damaged",
                quantum.scale.to_array()
            ));
        }
        let b = header.bounds();
        let (lo, hi) = (
            DVec3::new(b.min.x, b.min.y, b.min.z),
            DVec3::new(b.max.x, b.max.y, b.max.z),
        );
        // Damaged header bounds: take the origin from the first chunk instead.
        let georef = (lo.is_finite() && hi.is_finite() && lo.cmple(hi).all())
            .then(|| Georef::centred(lo, hi, Some(quantum)));
        let buf = PointDataBuilder::new().for_header(&header).build();
        Ok(Self {
            reader,
            header,
            georef,
            fields,
            normals,
            buf,
            read: 0,
        })
    }

    /// The header facts.
    pub fn info(&self) -> LasInfo {
        let h = &self.header;
        let t = h.transforms();
        let b = h.bounds();
        LasInfo {
            version: h.version().to_string(),
            point_format: h.point_format().to_u8().unwrap_or(255),
            compressed: h.point_format().is_compressed,
            points: h.number_of_points(),
            scale: [t.x.scale, t.y.scale, t.z.scale],
            offset: [t.x.offset, t.y.offset, t.z.offset],
            bounds: [[b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z]],
            extra_bytes: self.fields.iter().map(|f| f.name.clone()).collect(),
            vlrs: h.all_vlrs().count(),
            generating_software: h.generating_software().to_string(),
            exact: {
                let half = [
                    (b.max.x - b.min.x) / t.x.scale,
                    (b.max.y - b.min.y) / t.y.scale,
                    (b.max.z - b.min.z) / t.z.scale,
                ];
                half.iter()
                    .all(|h| h.is_finite() && *h * 0.5 < (1u64 << 23) as f64)
            },
        }
    }

    /// The header, for a lossless LAS→LAS copy.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Points the header announces.
    pub fn len(&self) -> u64 {
        self.header.number_of_points()
    }

    /// True when the header announces no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Decodes the next chunk of raw records into the reused buffer; `Ok(None)` at the end.
    pub fn next_raw(&mut self) -> Result<Option<&PointData>, String> {
        let (reader, buf) = (&mut self.reader, &mut self.buf);
        // Bounded by bytes too, so a damaged record length cannot ask for gigabytes.
        let rec = self.header.point_format().len().max(1) as u64;
        let want = (CHUNK_BYTES / rec).clamp(1, CHUNK);
        let n = guarded(|| reader.fill_points(want, buf))
            .map_err(|e| format!("point {}: {e}", self.read))?
            .map_err(|e| format!("point {}: {}", self.read, las_err(e)))?;
        if n == 0 {
            if self.read < self.len() {
                return Err(format!(
                    "the header announces {} points but the file holds {}; it is truncated",
                    self.len(),
                    self.read
                ));
            }
            return Ok(None);
        }
        self.read += n;
        Ok(Some(&self.buf))
    }

    /// The next chunk as a cloud sharing one georef with every other chunk; `Ok(None)` at
    /// the end.
    pub fn next_chunk(&mut self) -> Result<Option<PointCloud>, String> {
        if self.next_raw()?.is_none() {
            return Ok(None);
        }
        let pd = &self.buf;
        let georef = *self.georef.get_or_insert_with(|| {
            let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            for ((x, y), z) in pd.x().zip(pd.y()).zip(pd.z()) {
                let p = DVec3::new(x, y, z);
                lo = lo.min(p);
                hi = hi.max(p);
            }
            let t = self.header.transforms();
            Georef::centred(
                lo,
                hi,
                Some(Quantum {
                    scale: DVec3::new(t.x.scale, t.y.scale, t.z.scale),
                    offset: DVec3::new(t.x.offset, t.y.offset, t.z.offset),
                }),
            )
        });
        let positions: Vec<Vec3> = pd
            .x()
            .zip(pd.y())
            .zip(pd.z())
            .map(|((x, y), z)| georef.local(DVec3::new(x, y, z)))
            .collect();
        let mut cloud = PointCloud::from_positions(positions);
        cloud.georef = Some(georef);
        let n = cloud.len();
        let mut columns: Vec<(String, AttrData)> = Vec::new();
        let mut set = |name: &str, data: AttrData| columns.push((name.to_string(), data));
        set(
            "intensity",
            AttrData::U32(pd.intensity().map(u32::from).collect()),
        );
        set(
            "classification",
            AttrData::U32(pd.classification().map(u32::from).collect()),
        );
        if let Some(rgb) = pd.rgb() {
            let (mut r, mut g, mut b) = (
                Vec::with_capacity(n),
                Vec::with_capacity(n),
                Vec::with_capacity(n),
            );
            for (cr, cg, cb) in rgb {
                r.push(cr as u32);
                g.push(cg as u32);
                b.push(cb as u32);
            }
            set("red", AttrData::U32(r));
            set("green", AttrData::U32(g));
            set("blue", AttrData::U32(b));
        }
        if !self.fields.is_empty() {
            let rec = pd.record_len();
            let extra = self.header.point_format().extra_bytes as usize;
            let records = || pd.raw_bytes().chunks_exact(rec).map(|r| &r[rec - extra..]);
            let value = |f: &ExtraField| -> Vec<f64> {
                records().map(|e| f.value(e).unwrap_or(0.0)).collect()
            };
            if let Some([a, b, c]) = self.normals {
                let (xa, xb, xc) = (
                    value(&self.fields[a]),
                    value(&self.fields[b]),
                    value(&self.fields[c]),
                );
                cloud.normals = Some(
                    (0..n)
                        .map(|i| Vec3::new(xa[i] as f32, xb[i] as f32, xc[i] as f32))
                        .collect(),
                );
            }
            for (k, f) in self.fields.iter().enumerate() {
                let is_normal = self.normals.is_some_and(|nk| nk.contains(&k));
                if is_normal || matches!(f.ty, ExtraType::Opaque(_)) || f.name.is_empty() {
                    continue;
                }
                let v = value(f);
                let unsigned = matches!(f.ty, ExtraType::U8 | ExtraType::U16 | ExtraType::U32)
                    && f.scale.is_none()
                    && f.add.is_none();
                let data = if unsigned {
                    AttrData::U32(v.into_iter().map(|x| x as u32).collect())
                } else {
                    AttrData::F32(v.into_iter().map(|x| x as f32).collect())
                };
                set(&f.name, data);
            }
        }
        for (name, data) in columns {
            // Every column is built with one value per record.
            let _ = cloud.set_attribute(&name, data);
        }
        Ok(Some(cloud))
    }
}

/// Decodes a whole LAS/LAZ file (unvalidated).
pub fn parse(bytes: &[u8]) -> Result<PointCloud, String> {
    let mut src = LasChunks::from_bytes(bytes.to_vec())?;
    PointCloud::gather(|| src.next_chunk())?.ok_or_else(|| "the file holds no points".to_string())
}

/// How a cloud's columns map onto LAS point records.
#[derive(Debug, Clone)]
pub struct Layout {
    header: Header,
    quantum: Quantum,
    extras: Vec<(String, ExtraType)>,
    extra_len: usize,
}

fn pick_quantum(cloud: &PointCloud) -> Quantum {
    if let Some(q) = cloud.georef.and_then(|g| g.quantum) {
        return q;
    }
    let offset = cloud.georef.map_or(DVec3::ZERO, |g| g.origin);
    let reach = cloud
        .positions
        .iter()
        .fold(0.0f64, |m, p| m.max(p.abs().max_element() as f64));
    // The finest power of ten that keeps every raw coordinate well inside an i32.
    let step = 10f64
        .powf((reach.max(1e-30) / 1e9).log10().ceil())
        .max(1e-12);
    Quantum {
        scale: DVec3::splat(step),
        offset,
    }
}

impl Layout {
    /// The layout for `cloud`: LAS 1.4, format 7 when it has red/green/blue, else 6;
    /// normals and every non-standard column as extra bytes; the cloud's own grid if it came
    /// from LAS, else a power-of-ten scale fine enough for f32 positions.
    pub fn for_cloud(cloud: &PointCloud, compressed: bool) -> Result<Self, String> {
        Self::with_grid(cloud, compressed, None)
    }

    /// As [`Layout::for_cloud`], with `grid` used when the cloud has none of its own (a
    /// streamed source whose first chunk does not show the whole extent).
    pub fn with_grid(
        cloud: &PointCloud,
        compressed: bool,
        grid: Option<Quantum>,
    ) -> Result<Self, String> {
        let rgb = ["red", "green", "blue"]
            .iter()
            .all(|n| cloud.attribute(n).is_some());
        let mut extras: Vec<(String, ExtraType)> = Vec::new();
        if cloud.normals.is_some() {
            for n in ["nx", "ny", "nz"] {
                extras.push((n.into(), ExtraType::F32));
            }
        }
        for a in &cloud.attributes {
            let standard = STANDARD.contains(&a.name.as_str())
                && (rgb || !["red", "green", "blue"].contains(&a.name.as_str()));
            if standard {
                continue;
            }
            if a.name.len() > 32 {
                return Err(format!(
                    "column '{}' has a name longer than LAS's 32 bytes; rename it",
                    a.name
                ));
            }
            let ty = match a.data {
                AttrData::F32(_) => ExtraType::F32,
                AttrData::U32(_) => ExtraType::U32,
            };
            extras.push((a.name.clone(), ty));
        }
        let extra_len: usize = extras.iter().map(|(_, t)| t.size()).sum();
        let mut format = Format::new(if rgb { 7 } else { 6 }).map_err(las_err)?;
        format.extra_bytes = extra_len as u16;
        format.is_compressed = compressed;
        let quantum = match (cloud.georef.and_then(|g| g.quantum), grid) {
            (None, Some(g)) => g,
            _ => pick_quantum(cloud),
        };
        let mut b = Builder::from((1, 4));
        b.point_format = format;
        b.generating_software = format!("crease {}", env!("CARGO_PKG_VERSION"));
        b.transforms.x = Transform {
            scale: quantum.scale.x,
            offset: quantum.offset.x,
        };
        b.transforms.y = Transform {
            scale: quantum.scale.y,
            offset: quantum.offset.y,
        };
        b.transforms.z = Transform {
            scale: quantum.scale.z,
            offset: quantum.offset.z,
        };
        if !extras.is_empty() {
            let refs: Vec<(&str, ExtraType)> =
                extras.iter().map(|(n, t)| (n.as_str(), *t)).collect();
            b.vlrs.push(Vlr {
                user_id: extra_bytes::USER_ID.into(),
                record_id: extra_bytes::RECORD_ID,
                description: "crease columns".into(),
                data: extra_bytes::encode(&refs),
            });
        }
        let header = b.into_header().map_err(las_err)?;
        Ok(Self {
            header,
            quantum,
            extras,
            extra_len,
        })
    }

    fn point(&self, cloud: &PointCloud, i: usize, extra: &mut Vec<u8>) -> Point {
        let w = match cloud.georef {
            Some(g) => g.world(cloud.positions[i]),
            None => cloud.positions[i].as_dvec3(),
        };
        let q = self.quantum;
        let w = ((w - q.offset) / q.scale).round() * q.scale + q.offset;
        let col = |name: &str| cloud.attribute(name).map(|a| a.get_f32(i));
        let u16_of = |name: &str| col(name).map_or(0, |v| v.clamp(0.0, 65535.0) as u16);
        let class = col("classification").map_or(1, |v| v.clamp(0.0, 255.0) as u8);
        let (classification, is_overlap) = match Classification::new(class) {
            Ok(c) => (c, false),
            Err(_) => (Classification::Unclassified, true),
        };
        extra.clear();
        for (name, ty) in &self.extras {
            let v = match name.as_str() {
                "nx" | "ny" | "nz" if cloud.normals.is_some() => {
                    let n = cloud.normals.as_ref().map_or(Vec3::ZERO, |n| n[i]);
                    match name.as_str() {
                        "nx" => n.x,
                        "ny" => n.y,
                        _ => n.z,
                    }
                }
                _ => col(name).unwrap_or(0.0),
            };
            match ty {
                ExtraType::U32 => {
                    let u = match cloud.attribute(name) {
                        Some(AttrData::U32(v)) => v[i],
                        _ => v.max(0.0) as u32,
                    };
                    extra.extend_from_slice(&u.to_le_bytes())
                }
                _ => extra.extend_from_slice(&v.to_le_bytes()),
            }
        }
        let has_color = self.header.point_format().has_color;
        Point {
            x: w.x,
            y: w.y,
            z: w.z,
            intensity: u16_of("intensity"),
            return_number: 1,
            number_of_returns: 1,
            classification,
            is_overlap,
            gps_time: Some(0.0),
            color: has_color.then(|| Color::new(u16_of("red"), u16_of("green"), u16_of("blue"))),
            extra_bytes: extra.clone(),
            ..Default::default()
        }
    }
}

/// Writes LAS/LAZ records chunk by chunk to `W`.
pub struct LasSink<W: 'static + Write + Seek + Send + Sync> {
    /// `None` once finished.
    writer: Option<las::Writer<W>>,
    layout: Layout,
    extra: Vec<u8>,
    written: u64,
}

impl<W: 'static + Write + Seek + Send + Sync> LasSink<W> {
    /// A writer with `layout` (made from the first chunk) to `w`.
    pub fn new(w: W, layout: Layout) -> Result<Self, String> {
        let writer = las::Writer::new(w, layout.header.clone()).map_err(las_err)?;
        Ok(Self {
            writer: Some(writer),
            extra: Vec::with_capacity(layout.extra_len),
            layout,
            written: 0,
        })
    }

    /// Appends every point of `chunk` (its columns must match the first chunk's).
    pub fn write(&mut self, chunk: &PointCloud) -> Result<(), String> {
        let Some(writer) = self.writer.as_mut() else {
            return Err("the LAS writer is already finished".into());
        };
        let q = self.layout.quantum;
        for i in 0..chunk.len() {
            let raw = (chunk.world(i) - q.offset) / q.scale;
            if raw.abs().max_element() >= i32::MAX as f64 {
                return Err(format!(
                    "point {} at {:?} lies outside the LAS coordinate grid (scale {:?}, \
                     offset {:?}) chosen from the first points; write .ply instead, or LAS \
                     from a whole-cloud command",
                    self.written + i as u64,
                    chunk.world(i).to_array(),
                    q.scale.to_array(),
                    q.offset.to_array()
                ));
            }
            let p = self.layout.point(chunk, i, &mut self.extra);
            writer.write_point(p).map_err(las_err)?;
        }
        self.written += chunk.len() as u64;
        Ok(())
    }

    /// Rewrites the header with the final counts and bounds; returns the sink.
    pub fn finish(mut self) -> Result<W, String> {
        let mut w = self
            .writer
            .take()
            .ok_or("the LAS writer is already finished")?;
        let closed = w.close().map_err(las_err);
        if let Err(e) = closed {
            // las::Writer's Drop retries the close and panics when it fails again.
            std::mem::forget(w);
            return Err(e);
        }
        w.into_inner().map_err(las_err)
    }
}

impl<W: 'static + Write + Seek + Send + Sync> Drop for LasSink<W> {
    fn drop(&mut self) {
        // An abandoned sink (an error half-way) must not panic in las::Writer's Drop.
        if let Some(mut w) = self.writer.take() {
            if w.close().is_err() {
                std::mem::forget(w);
            }
        }
    }
}

/// Encodes `cloud` as LAS, or LAZ when `compressed`.
pub fn to_bytes(cloud: &PointCloud, compressed: bool) -> Result<Vec<u8>, String> {
    let layout = Layout::for_cloud(cloud, compressed)?;
    let mut sink = LasSink::new(Cursor::new(Vec::new()), layout)?;
    sink.write(cloud)?;
    Ok(sink.finish()?.into_inner())
}

/// Copies every record of `src` unchanged (all fields, VLRs and the grid) to `w`, as LAZ when
/// `compressed`; `progress` gets the points copied so far.
pub fn copy<W: 'static + Write + Seek + Send + Sync>(
    src: &mut LasChunks,
    w: W,
    compressed: bool,
    mut progress: impl FnMut(u64),
) -> Result<W, String> {
    let mut b = Builder::from(src.header().clone());
    b.point_format.is_compressed = compressed;
    // The source's LASzip VLR describes its own compression; the writer adds a fresh one.
    b.vlrs.retain(|v| v.user_id != "laszip encoded");
    let header = b.into_header().map_err(las_err)?;
    let mut writer = las::Writer::new(w, header).map_err(las_err)?;
    let mut done = 0;
    while let Some(pd) = src.next_raw()? {
        done += pd.len() as u64;
        writer.write_points(pd).map_err(las_err)?;
        progress(done);
    }
    writer.close().map_err(las_err)?;
    writer.into_inner().map_err(las_err)
}

/// A buffered file writer for [`LasSink`] and [`copy`].
pub fn file_writer(f: std::fs::File) -> BufWriter<std::fs::File> {
    BufWriter::with_capacity(1 << 20, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud at UTM-sized coordinates on a millimetre grid, with normals and crease columns.
    fn utm_cloud(n: usize) -> PointCloud {
        let q = Quantum {
            scale: DVec3::splat(0.001),
            offset: DVec3::new(500_000.0, 4_000_000.0, 0.0),
        };
        let g = Georef::centred(
            DVec3::new(500_100.0, 4_000_200.0, 80.0),
            DVec3::new(500_900.0, 4_000_700.0, 120.0),
            Some(q),
        );
        let world: Vec<DVec3> = (0..n)
            .map(|i| {
                let t = i as f64;
                let w = DVec3::new(
                    500_100.0 + t * 0.8123,
                    4_000_200.0 + t * 0.5011,
                    80.0 + t * 0.04,
                );
                ((w - q.offset) / q.scale).round() * q.scale + q.offset
            })
            .collect();
        let mut c = PointCloud::from_positions(world.iter().map(|w| g.local(*w)).collect());
        c.georef = Some(g);
        c.normals = Some(vec![Vec3::Z; n]);
        c.set_attribute(
            "sharpness",
            AttrData::F32((0..n).map(|i| i as f32 / n as f32).collect()),
        )
        .unwrap();
        c.set_attribute("patch", AttrData::U32((0..n as u32).collect()))
            .unwrap();
        c.set_attribute("intensity", AttrData::U32(vec![1234; n]))
            .unwrap();
        c
    }

    #[test]
    fn utm_coordinates_survive_las_and_laz_exactly_on_their_grid() {
        let c = utm_cloud(1000);
        let want: Vec<DVec3> = (0..c.len()).map(|i| c.world(i)).collect();
        for compressed in [false, true] {
            let back = parse(&to_bytes(&c, compressed).unwrap()).unwrap();
            assert_eq!(back.len(), c.len());
            for (i, w) in want.iter().enumerate() {
                assert_eq!(
                    back.world(i),
                    *w,
                    "point {i} moved (compressed: {compressed})"
                );
            }
            assert_eq!(back.normals, c.normals);
            assert_eq!(back.attribute("patch"), c.attribute("patch"));
            assert_eq!(back.attribute("sharpness"), c.attribute("sharpness"));
            assert_eq!(back.attribute("intensity"), c.attribute("intensity"));
        }
    }

    #[test]
    fn a_cloud_without_a_grid_gets_one_finer_than_its_f32_positions() {
        let mut c = PointCloud::from_positions(vec![Vec3::new(0.1, -0.25, 0.333), Vec3::ONE]);
        c.set_attribute("edge", AttrData::U32(vec![0, 1])).unwrap();
        let back = parse(&to_bytes(&c, false).unwrap()).unwrap();
        for i in 0..2 {
            assert!(
                (back.world(i) - c.positions[i].as_dvec3())
                    .abs()
                    .max_element()
                    < 1e-7
            );
        }
        assert_eq!(back.attribute("edge"), c.attribute("edge"));
    }

    #[test]
    fn truncated_and_damaged_files_are_errors_that_say_so() {
        let bytes = to_bytes(&utm_cloud(2000), false).unwrap();
        let err = parse(&bytes[..bytes.len() - 100]).unwrap_err();
        assert!(err.contains("truncated") || err.contains("LAS"), "{err}");
        assert!(parse(b"LASF but not really").is_err());
        let laz = to_bytes(&utm_cloud(2000), true).unwrap();
        assert!(parse(&laz[..laz.len() / 2]).is_err());
    }

    #[test]
    fn regression_an_evlr_announcing_exabytes_is_an_error_not_an_abort() {
        for compressed in [false, true] {
            let mut b = to_bytes(&utm_cloud(50), compressed).unwrap();
            assert_eq!((b[24], b[25]), (1, 4), "the writer should write LAS 1.4");
            // One EVLR header at the end whose record length is 8.85e18 bytes.
            let start = b.len() as u64;
            b[235..243].copy_from_slice(&start.to_le_bytes());
            b[243..247].copy_from_slice(&1u32.to_le_bytes());
            let mut evlr = vec![0u8; 60];
            evlr[20..28].copy_from_slice(&8_850_000_000_000_000_000u64.to_le_bytes());
            b.extend_from_slice(&evlr);
            let err = parse(&b).unwrap_err();
            assert!(err.contains("extended VLR"), "{err}");
            // Past the end of the file altogether.
            b.truncate(start as usize);
            b[235..243].copy_from_slice(&(start + 1000).to_le_bytes());
            let err = parse(&b).unwrap_err();
            assert!(err.contains("past the end"), "{err}");
        }
    }

    #[test]
    fn regression_a_point_off_the_first_chunks_grid_is_an_error_not_a_panic_in_drop() {
        let near = PointCloud::from_positions(vec![Vec3::ZERO, Vec3::ONE]);
        let far = PointCloud::from_positions(vec![Vec3::splat(1.0e4)]);
        let layout = Layout::for_cloud(&near, true).unwrap();
        let mut sink = LasSink::new(Cursor::new(Vec::new()), layout).unwrap();
        sink.write(&near).unwrap();
        let err = sink.write(&far).unwrap_err();
        assert!(err.contains("outside the LAS coordinate grid"), "{err}");
        drop(sink);
    }
}
