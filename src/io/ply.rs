//! Stanford PLY: header and list elements through `ply-rs-bw`, plus a checked fast path
//! for binary elements made only of scalars (the common vertex layout).

use std::io::{Cursor, Write};

use glam::{DVec3, Vec3};
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Header, Property, PropertyDef, PropertyType,
    ScalarType,
};

use crate::core::cloud::{AttrData, Georef, PointCloud, Quantum};

/// What a PLY file holds: the vertex cloud and, for meshes, triangles (polygons fanned).
#[derive(Debug, Clone, Default)]
pub struct PlyData {
    /// Vertices with normals and every other vertex property as a column.
    pub cloud: PointCloud,
    /// Triangles indexing `cloud.positions`.
    pub faces: Vec<[u32; 3]>,
    /// Segments of an `edge` element (`vertex1`, `vertex2`), as `crease edges` writes them;
    /// `None` without an `edge` element (an element of 0 edges gives an empty list).
    pub edges: Option<Vec<[u32; 2]>>,
}

/// An edge endpoint index from a decoded scalar.
fn edge_index(v: f64) -> Result<u32, String> {
    if v >= 0.0 && v <= u32::MAX as f64 && v.fract() == 0.0 {
        Ok(v as u32)
    } else {
        Err(format!(
            "edge vertex index {v} is not a non-negative integer"
        ))
    }
}

#[derive(Clone, Copy)]
enum Slot {
    Pos(usize),
    Normal(usize),
    Attr(usize),
}

/// A `Copy` mirror of ply-rs-bw's scalar types for the decoding loop.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl From<&ScalarType> for Ty {
    fn from(t: &ScalarType) -> Self {
        match t {
            ScalarType::Char => Ty::I8,
            ScalarType::UChar => Ty::U8,
            ScalarType::Short => Ty::I16,
            ScalarType::UShort => Ty::U16,
            ScalarType::Int => Ty::I32,
            ScalarType::UInt => Ty::U32,
            ScalarType::Float => Ty::F32,
            ScalarType::Double => Ty::F64,
        }
    }
}

impl From<Ty> for ScalarType {
    fn from(t: Ty) -> Self {
        match t {
            Ty::I8 => ScalarType::Char,
            Ty::U8 => ScalarType::UChar,
            Ty::I16 => ScalarType::Short,
            Ty::U16 => ScalarType::UShort,
            Ty::I32 => ScalarType::Int,
            Ty::U32 => ScalarType::UInt,
            Ty::F32 => ScalarType::Float,
            Ty::F64 => ScalarType::Double,
        }
    }
}

fn scalar_size(t: Ty) -> usize {
    match t {
        Ty::I8 | Ty::U8 => 1,
        Ty::I16 | Ty::U16 => 2,
        Ty::I32 | Ty::U32 | Ty::F32 => 4,
        Ty::F64 => 8,
    }
}

fn is_integer(t: Ty) -> bool {
    !matches!(t, Ty::F32 | Ty::F64)
}

#[inline(always)]
fn read_scalar(b: &[u8], t: Ty, be: bool) -> f64 {
    macro_rules! get {
        ($ty:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(&b[..$n]);
            (if be {
                <$ty>::from_be_bytes(a)
            } else {
                <$ty>::from_le_bytes(a)
            }) as f64
        }};
    }
    match t {
        Ty::I8 => b[0] as i8 as f64,
        Ty::U8 => b[0] as f64,
        Ty::I16 => get!(i16, 2),
        Ty::U16 => get!(u16, 2),
        Ty::I32 => get!(i32, 4),
        Ty::U32 => get!(u32, 4),
        Ty::F32 => get!(f32, 4),
        Ty::F64 => get!(f64, 8),
    }
}

fn property_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v as f64,
        Property::UChar(v) => v as f64,
        Property::Short(v) => v as f64,
        Property::UShort(v) => v as f64,
        Property::Int(v) => v as f64,
        Property::UInt(v) => v as f64,
        Property::Float(v) => v as f64,
        Property::Double(v) => v,
        _ => return None,
    })
}

fn slot_of(name: &str) -> Option<Slot> {
    Some(match name {
        "x" => Slot::Pos(0),
        "y" => Slot::Pos(1),
        "z" => Slot::Pos(2),
        "nx" | "normal_x" => Slot::Normal(0),
        "ny" | "normal_y" => Slot::Normal(1),
        "nz" | "normal_z" => Slot::Normal(2),
        _ => return None,
    })
}

/// Collects vertex properties row by row into positions, normals and attribute columns.
struct VertexSink {
    slots: Vec<Option<Slot>>,
    attr_names: Vec<String>,
    attr_int: Vec<bool>,
    attrs: Vec<Vec<f64>>,
    has_normals: bool,
    positions: Vec<Vec3>,
    /// World positions, for double coordinates (kept exact through a georef).
    world: Vec<DVec3>,
    double: bool,
    normals: Vec<Vec3>,
    row_pos: [f64; 3],
    row_nrm: [f32; 3],
}

impl VertexSink {
    fn new(def: &ElementDef) -> Result<Self, String> {
        let mut slots = Vec::new();
        let mut attr_names = Vec::new();
        let mut attr_int = Vec::new();
        let mut seen = [false; 6];
        let mut double = false;
        for p in def.properties.values() {
            if let (PropertyType::Scalar(ScalarType::Double), Some(Slot::Pos(_))) =
                (&p.data_type, slot_of(&p.name))
            {
                double = true;
            }
            let slot = match (&p.data_type, slot_of(&p.name)) {
                (PropertyType::Scalar(_), Some(s)) => {
                    let k = match s {
                        Slot::Pos(i) => i,
                        Slot::Normal(i) => 3 + i,
                        Slot::Attr(_) => unreachable!(),
                    };
                    seen[k] = true;
                    Some(s)
                }
                (PropertyType::Scalar(t), None) => {
                    attr_names.push(p.name.clone());
                    attr_int.push(is_integer(t.into()));
                    Some(Slot::Attr(attr_names.len() - 1))
                }
                // List properties on vertices carry nothing we use; they are skipped.
                (PropertyType::List(..), _) => None,
            };
            slots.push(slot);
        }
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            if !seen[k] {
                return Err(format!("the vertex element has no '{name}' property"));
            }
        }
        let has_normals = seen[3] && seen[4] && seen[5];
        let n = attr_names.len();
        Ok(Self {
            slots,
            attr_names,
            attr_int,
            attrs: vec![Vec::new(); n],
            has_normals,
            positions: Vec::new(),
            world: Vec::new(),
            double,
            normals: Vec::new(),
            row_pos: [0.0; 3],
            row_nrm: [0.0; 3],
        })
    }

    fn reserve(&mut self, n: usize) {
        if self.double {
            self.world.reserve_exact(n);
        } else {
            self.positions.reserve_exact(n);
        }
        if self.has_normals {
            self.normals.reserve_exact(n);
        }
        for a in &mut self.attrs {
            a.reserve_exact(n);
        }
    }

    #[inline(always)]
    fn set(&mut self, k: usize, v: f64) {
        match self.slots[k] {
            Some(Slot::Pos(i)) => self.row_pos[i] = v,
            Some(Slot::Normal(i)) => self.row_nrm[i] = v as f32,
            Some(Slot::Attr(i)) => self.attrs[i].push(v),
            None => {}
        }
    }

    #[inline(always)]
    fn end_row(&mut self) {
        if self.double {
            self.world.push(DVec3::from_array(self.row_pos));
        } else {
            self.positions
                .push(DVec3::from_array(self.row_pos).as_vec3());
        }
        if self.has_normals {
            self.normals.push(Vec3::from_array(self.row_nrm));
        }
    }

    fn finish(self) -> Result<PointCloud, String> {
        let mut cloud = if self.double {
            let lo = self.world.iter().fold(DVec3::INFINITY, |a, b| a.min(*b));
            let hi = self
                .world
                .iter()
                .fold(DVec3::NEG_INFINITY, |a, b| a.max(*b));
            let g = if lo.is_finite() && hi.is_finite() {
                Georef::centred(lo, hi, None)
            } else {
                Georef {
                    origin: DVec3::ZERO,
                    quantum: None,
                }
            };
            let mut c =
                PointCloud::from_positions(self.world.iter().map(|w| g.local(*w)).collect());
            c.georef = Some(g);
            c
        } else {
            PointCloud::from_positions(self.positions)
        };
        if self.has_normals {
            cloud.normals = Some(self.normals);
        }
        for ((name, int), vals) in self
            .attr_names
            .into_iter()
            .zip(self.attr_int)
            .zip(self.attrs)
        {
            let data = if int && vals.iter().all(|v| *v >= 0.0 && *v <= u32::MAX as f64) {
                AttrData::U32(vals.into_iter().map(|v| v as u32).collect())
            } else {
                AttrData::F32(vals.into_iter().map(|v| v as f32).collect())
            };
            cloud
                .set_attribute(&name, data)
                .map_err(|e| e.to_string())?;
        }
        Ok(cloud)
    }
}

fn scalar_layout(def: &ElementDef) -> Option<Vec<Ty>> {
    def.properties
        .values()
        .map(|p| match &p.data_type {
            PropertyType::Scalar(t) => Some(t.into()),
            PropertyType::List(..) => None,
        })
        .collect()
}

/// The first line of a (possibly multi-line) library error.
fn first_line(e: &dyn std::fmt::Display) -> String {
    e.to_string()
        .lines()
        .next()
        .unwrap_or_default()
        .trim()
        .to_string()
}

fn read_header(bytes: &[u8]) -> Result<(Header, usize), String> {
    let parser = Parser::<DefaultElement>::new();
    let mut reader = Reader::new(Cursor::new(bytes));
    let header = parser
        .read_header(&mut reader)
        .map_err(|e| format!("invalid PLY header: {}", first_line(&e)))?;
    let pos = reader.get_ref().position() as usize;
    Ok((header, pos))
}

/// Number of faces a PLY file declares, from its header alone.
pub fn face_count(bytes: &[u8]) -> Option<usize> {
    let (h, _) = read_header(bytes).ok()?;
    h.elements.get("face").map(|e| e.count)
}

/// Parses a whole PLY file. Unknown elements and properties are skipped or kept, never an error.
pub fn parse(bytes: &[u8]) -> Result<PlyData, String> {
    let (header, mut pos) = read_header(bytes)?;
    let be = header.encoding == Encoding::BinaryBigEndian;
    let binary = header.encoding != Encoding::Ascii;
    let parser = Parser::<DefaultElement>::new();
    let mut out = PlyData::default();
    let mut have_vertex = false;
    for def in header.elements.values() {
        let remaining = bytes.len() - pos.min(bytes.len());
        let is_vertex = def.name == "vertex";
        let is_face = def.name == "face";
        let layout = scalar_layout(def);
        if def.count > 0 && def.properties.is_empty() {
            if binary {
                continue;
            }
            return Err(format!("element '{}' declares no properties", def.name));
        }
        if let (true, Some(types)) = (binary, &layout) {
            let rec: usize = types.iter().map(|t| scalar_size(*t)).sum();
            let need = def.count.checked_mul(rec).filter(|n| *n <= remaining).ok_or_else(|| {
                format!(
                    "header announces {} '{}' elements ({} bytes each) but only {remaining} bytes follow",
                    def.count, def.name, rec
                )
            })?;
            let data = &bytes[pos..pos + need];
            pos += need;
            if is_vertex {
                let mut sink = VertexSink::new(def)?;
                sink.reserve(def.count);
                for row in data.chunks_exact(rec) {
                    let mut off = 0;
                    for (k, t) in types.iter().enumerate() {
                        sink.set(k, read_scalar(&row[off..], *t, be));
                        off += scalar_size(*t);
                    }
                    sink.end_row();
                }
                out.cloud = sink.finish()?;
                have_vertex = true;
            } else if def.name == "edge" {
                let at = |name: &str| def.properties.keys().position(|k| k == name);
                let (Some(a), Some(b)) = (at("vertex1"), at("vertex2")) else {
                    return Err("the edge element needs 'vertex1' and 'vertex2'".into());
                };
                let offs: Vec<usize> = types
                    .iter()
                    .scan(0, |o, t| {
                        let here = *o;
                        *o += scalar_size(*t);
                        Some(here)
                    })
                    .collect();
                let edges = out.edges.get_or_insert_with(Vec::new);
                edges.reserve(def.count);
                for row in data.chunks_exact(rec) {
                    let v1 = read_scalar(&row[offs[a]..], types[a], be);
                    let v2 = read_scalar(&row[offs[b]..], types[b], be);
                    edges.push([edge_index(v1)?, edge_index(v2)?]);
                }
            }
            continue;
        }
        if have_vertex && !is_face && !out.faces.is_empty() {
            break;
        }
        // Any element takes at least one byte per entry, so this bounds the count.
        if def.count > remaining {
            return Err(format!(
                "header announces {} '{}' elements but only {remaining} bytes follow",
                def.count, def.name
            ));
        }
        let mut reader = Reader::new(Cursor::new(bytes));
        reader.get_mut().set_position(pos as u64);
        let elems = parser
            .read_payload_for_element(&mut reader, def, &header)
            .map_err(|e| format!("element '{}': {}", def.name, first_line(&e)))?;
        pos = reader.get_ref().position() as usize;
        if is_vertex {
            let mut sink = VertexSink::new(def)?;
            sink.reserve(elems.len());
            for e in &elems {
                for (k, (name, _)) in def.properties.iter().enumerate() {
                    if let Some(v) = e.get(name).and_then(property_f64) {
                        sink.set(k, v);
                    }
                }
                sink.end_row();
            }
            out.cloud = sink.finish()?;
            have_vertex = true;
        } else if def.name == "edge" {
            let edges = out.edges.get_or_insert_with(Vec::new);
            for e in &elems {
                let v = |k: &str| {
                    e.get(k)
                        .and_then(property_f64)
                        .ok_or_else(|| format!("edge element without a scalar '{k}'"))
                        .and_then(edge_index)
                };
                edges.push([v("vertex1")?, v("vertex2")?]);
            }
        } else if is_face {
            let key = ["vertex_indices", "vertex_index"]
                .into_iter()
                .find(|k| def.properties.contains_key(*k))
                .ok_or("the face element has no 'vertex_indices' list")?;
            out.faces.reserve(elems.len());
            for e in &elems {
                let idx = e.get(key).and_then(Property::to_u32_list).ok_or_else(|| {
                    format!("face '{key}' must be a list of non-negative integers")
                })?;
                for w in 1..idx.len().saturating_sub(1) {
                    out.faces.push([idx[0], idx[w], idx[w + 1]]);
                }
            }
        }
    }
    if !have_vertex {
        return Err("the file has no vertex element".into());
    }
    if let Some(g) = &mut out.cloud.georef {
        g.quantum = quantum_of(&header.comments);
    }
    Ok(out)
}

/// The vertex element of a binary PLY read in chunks: what `crease upsample` streams from a
/// large file. Only a file whose first element is `vertex`, made of scalars with float
/// coordinates and no signed integer column, streams; [`PlyChunks::open`] says `None` for the
/// others, which [`parse`] reads whole (their georef and column types need every row).
pub struct PlyChunks {
    file: std::io::BufReader<std::fs::File>,
    def: ElementDef,
    types: Vec<Ty>,
    rec: usize,
    be: bool,
    left: usize,
    buf: Vec<u8>,
}

impl PlyChunks {
    /// Opens `path` and reads its header; `Ok(None)` when the file does not stream.
    pub fn open(path: &std::path::Path) -> Result<Option<Self>, String> {
        let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
        let size = file.metadata().map_err(|e| e.to_string())?.len();
        let parser = Parser::<DefaultElement>::new();
        let mut reader = Reader::new(std::io::BufReader::new(file));
        let header = parser
            .read_header(&mut reader)
            .map_err(|e| format!("invalid PLY header: {}", first_line(&e)))?;
        let mut file = reader.into_inner();
        let Some(def) = header.elements.values().next().cloned() else {
            return Ok(None);
        };
        let Some(types) = scalar_layout(&def) else {
            return Ok(None);
        };
        let coord_or_unsigned =
            def.properties
                .values()
                .zip(&types)
                .all(|(p, t)| match slot_of(&p.name) {
                    Some(Slot::Pos(_)) => *t != Ty::F64,
                    Some(_) => true,
                    None => !matches!(t, Ty::I8 | Ty::I16 | Ty::I32),
                });
        if header.encoding == Encoding::Ascii
            || def.name != "vertex"
            || def.properties.is_empty()
            || !coord_or_unsigned
        {
            return Ok(None);
        }
        VertexSink::new(&def)?;
        use std::io::Seek;
        let at = file.stream_position().map_err(|e| e.to_string())?;
        let rec: usize = types.iter().map(|t| scalar_size(*t)).sum();
        let remaining = size.saturating_sub(at);
        if (def.count as u64)
            .checked_mul(rec as u64)
            .is_none_or(|n| n > remaining)
        {
            return Err(format!(
                "header announces {} '{}' elements ({rec} bytes each) but only {remaining} bytes follow",
                def.count, def.name
            ));
        }
        Ok(Some(Self {
            file,
            left: def.count,
            def,
            types,
            rec,
            be: header.encoding == Encoding::BinaryBigEndian,
            buf: Vec::new(),
        }))
    }

    /// Vertices the header announces.
    pub fn count(&self) -> usize {
        self.def.count
    }

    /// Whether the vertices carry all three normal components.
    pub fn has_normals(&self) -> bool {
        let mut seen = [false; 3];
        for p in self.def.properties.values() {
            if let (PropertyType::Scalar(_), Some(Slot::Normal(i))) =
                (&p.data_type, slot_of(&p.name))
            {
                seen[i] = true;
            }
        }
        seen == [true; 3]
    }

    /// The next at most `max` vertices; `Ok(None)` after the last.
    pub fn next_chunk(&mut self, max: usize) -> Result<Option<PointCloud>, String> {
        use std::io::Read;
        if self.left == 0 {
            return Ok(None);
        }
        let n = self.left.min(max.max(1));
        self.buf.resize(n * self.rec, 0);
        self.file
            .read_exact(&mut self.buf)
            .map_err(|e| format!("vertex data ends early: {e}"))?;
        self.left -= n;
        let mut sink = VertexSink::new(&self.def)?;
        sink.reserve(n);
        for row in self.buf.chunks_exact(self.rec) {
            let mut off = 0;
            for (k, t) in self.types.iter().enumerate() {
                sink.set(k, read_scalar(&row[off..], *t, self.be));
                off += scalar_size(*t);
            }
            sink.end_row();
        }
        sink.finish().map(Some)
    }
}

struct Column<'a> {
    name: &'a str,
    ty: Ty,
    data: Option<&'a AttrData>,
}

fn columns(cloud: &PointCloud) -> Vec<Column<'_>> {
    const ORDER: [(&str, Ty); 4] = [
        ("sharpness", Ty::F32),
        ("patch", Ty::I32),
        ("edge", Ty::U8),
        ("sharpness_gt", Ty::F32),
    ];
    let mut cols: Vec<Column> = Vec::new();
    for (name, ty) in ORDER {
        if let Some(d) = cloud.attribute(name) {
            cols.push(Column {
                name,
                ty,
                data: Some(d),
            });
        }
    }
    for a in &cloud.attributes {
        if ORDER.iter().all(|(n, _)| *n != a.name) {
            let ty = match a.data {
                AttrData::F32(_) => Ty::F32,
                AttrData::U32(_) => Ty::U32,
            };
            cols.push(Column {
                name: &a.name,
                ty,
                data: Some(&a.data),
            });
        }
    }
    cols
}

/// One element of a header: its name, row count and scalar properties in order.
pub type ElementSpec<'a> = (&'a str, usize, &'a [(&'a str, ScalarType)]);

/// Appends a PLY header (binary little-endian, or ASCII when `ascii`) with one comment line.
pub fn write_header(out: &mut Vec<u8>, ascii: bool, comment: &str, elements: &[ElementSpec]) {
    let mut header = Header::new();
    header.encoding = if ascii {
        Encoding::Ascii
    } else {
        Encoding::BinaryLittleEndian
    };
    header.comments.push(comment.into());
    for (name, count, props) in elements {
        let mut def = ElementDef::new(name.to_string());
        def.count = *count;
        for (n, t) in props.iter() {
            def.properties.add(PropertyDef::new(
                n.to_string(),
                PropertyType::Scalar(t.clone()),
            ));
        }
        header.elements.add(def);
    }
    // Writing to a Vec cannot fail.
    let _ = ply_rs_bw::writer::Writer::<DefaultElement>::new().write_header(out, &header);
}

/// Serialises `cloud` as PLY: binary little-endian, or ASCII when `ascii`.
pub fn to_bytes(cloud: &PointCloud, ascii: bool) -> Vec<u8> {
    let mut out = header(cloud, cloud.len(), ascii);
    out.extend_from_slice(&rows(cloud, ascii));
    out
}

/// The PLY header for `count` vertices with `template`'s columns.
pub fn header(template: &PointCloud, count: usize, ascii: bool) -> Vec<u8> {
    // Georeferenced clouds keep their world coordinates: x y z as double.
    let pos_ty = if template.georef.is_some() {
        ScalarType::Double
    } else {
        ScalarType::Float
    };
    let mut names: Vec<(&str, ScalarType)> =
        vec![("x", pos_ty.clone()), ("y", pos_ty.clone()), ("z", pos_ty)];
    if template.normals.is_some() {
        names.extend([
            ("nx", ScalarType::Float),
            ("ny", ScalarType::Float),
            ("nz", ScalarType::Float),
        ]);
    }
    let cols = columns(template);
    names.extend(cols.iter().map(|c| (c.name, c.ty.into())));
    let mut comment = String::from("written by crease");
    if let Some(q) = template.georef.and_then(|g| g.quantum) {
        // Keeps a LAS source's grid, so LAS written from this file lands back on it.
        let (s, o) = (q.scale, q.offset);
        comment += &format!(
            "\ncomment {QUANTUM} {:e} {:e} {:e} {:e} {:e} {:e}",
            s.x, s.y, s.z, o.x, o.y, o.z
        );
    }
    let mut out = Vec::with_capacity(256);
    write_header(&mut out, ascii, &comment, &[("vertex", count, &names)]);
    out
}

/// The header comment that records a georeferenced cloud's coordinate grid.
const QUANTUM: &str = "crease-grid";

/// The grid a `comment crease-grid sx sy sz ox oy oz` line records.
fn quantum_of(comments: &[String]) -> Option<Quantum> {
    let c = comments.iter().find_map(|c| c.strip_prefix(QUANTUM))?;
    let v: Vec<f64> = c
        .split_whitespace()
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    let ok = v.len() == 6 && v.iter().all(|x| x.is_finite()) && v[..3].iter().all(|x| *x > 0.0);
    ok.then(|| Quantum {
        scale: DVec3::new(v[0], v[1], v[2]),
        offset: DVec3::new(v[3], v[4], v[5]),
    })
}

/// The vertex rows of `cloud`, in the layout [`header`] declares for it.
pub fn rows(cloud: &PointCloud, ascii: bool) -> Vec<u8> {
    let cols = columns(cloud);
    let per = 3 + 3 * cloud.normals.is_some() as usize + cols.len();
    let mut out = Vec::with_capacity(cloud.len() * per * 4);
    for i in 0..cloud.len() {
        let p = cloud.positions[i].to_array();
        let w = cloud.georef.map(|g| g.world(cloud.positions[i]).to_array());
        let n = cloud.normals.as_ref().map(|n| n[i].to_array());
        if ascii {
            let mut line = match w {
                Some(w) => format!("{} {} {}", w[0], w[1], w[2]),
                None => format!("{} {} {}", p[0], p[1], p[2]),
            };
            if let Some(n) = n {
                line += &format!(" {} {} {}", n[0], n[1], n[2]);
            }
            for c in &cols {
                let v = c.data.map_or(0.0, |d| d.get_f32(i));
                match c.ty {
                    Ty::F32 => line += &format!(" {v}"),
                    _ => line += &format!(" {}", int_value(c, i)),
                }
            }
            line.push('\n');
            out.extend_from_slice(line.as_bytes());
        } else {
            match w {
                Some(w) => w
                    .iter()
                    .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
                None => p
                    .iter()
                    .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
            }
            for v in n.iter().flatten() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for c in &cols {
                match c.ty {
                    Ty::F32 => {
                        let v = c.data.map_or(0.0, |d| d.get_f32(i));
                        out.extend_from_slice(&v.to_le_bytes());
                    }
                    Ty::U8 => out.push(int_value(c, i).min(255) as u8),
                    Ty::I32 => out.extend_from_slice(
                        &(int_value(c, i).min(i32::MAX as u64) as i32).to_le_bytes(),
                    ),
                    _ => out.extend_from_slice(&(int_value(c, i) as u32).to_le_bytes()),
                }
            }
        }
    }
    let _ = out.flush();
    out
}

fn int_value(c: &Column, i: usize) -> u64 {
    match c.data {
        Some(AttrData::U32(v)) => v[i] as u64,
        Some(AttrData::F32(v)) => v[i].max(0.0) as u64,
        None => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_cloud() -> PointCloud {
        let mut c =
            PointCloud::from_positions(vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(-1.5, 0.25, 1e-3)]);
        c.normals = Some(vec![Vec3::Z, Vec3::X]);
        c.set_attribute("sharpness", AttrData::F32(vec![0.5, 1.0]))
            .unwrap();
        c.set_attribute("patch", AttrData::U32(vec![7, 3])).unwrap();
        c.set_attribute("edge", AttrData::U32(vec![0, 1])).unwrap();
        c
    }

    #[test]
    fn binary_and_ascii_round_trip() {
        let c = sample_cloud();
        for ascii in [false, true] {
            let back = parse(&to_bytes(&c, ascii)).unwrap().cloud;
            assert_eq!(back, c, "ascii={ascii}");
        }
    }

    #[test]
    fn big_endian_doubles_and_alternate_normal_names() {
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\nproperty float normal_x\nproperty float normal_y\nproperty float normal_z\nproperty short weird\nend_header\n".to_vec();
        for v in [1.0f64, 2.0, 3.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        for v in [0.0f32, 1.0, 0.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        b.extend_from_slice(&(-4i16).to_be_bytes());
        let c = parse(&b).unwrap().cloud;
        assert_eq!(c.world(0), glam::DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(c.normals, Some(vec![Vec3::Y]));
        assert_eq!(c.attribute("weird"), Some(&AttrData::F32(vec![-4.0])));
    }

    #[test]
    fn ascii_faces_are_fanned_into_triangles() {
        let b = b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_index\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        let p = parse(b).unwrap();
        assert_eq!(p.faces, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn huge_announced_count_is_an_error_not_an_allocation() {
        for fmt in ["binary_little_endian", "ascii"] {
            let b = format!("ply\nformat {fmt} 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n");
            let e = parse(b.as_bytes()).unwrap_err();
            assert!(e.contains("4000000000"), "{e}");
        }
    }

    #[test]
    fn missing_coordinate_is_named() {
        let b = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n";
        assert!(parse(b).unwrap_err().contains("'z'"));
    }
}
