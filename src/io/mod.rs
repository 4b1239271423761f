//! Reading and writing point clouds and meshes, chosen by file extension.
//!
//! Parsers work on byte slices so that property tests and fuzzers can drive them directly;
//! the path-level functions add the file name to every error.

pub mod bin;
pub mod e57;
pub mod extra_bytes;
pub mod graph;
pub mod las;
pub mod npy;
pub mod obj;
pub mod off;
pub mod ply;
pub mod stl;
pub mod stream;
pub mod xyz;

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::core::cloud::{CloudError, NonFinitePolicy, PointCloud};
use crate::core::mesh::TriMesh;

/// Errors from reading or writing files.
#[derive(Debug, Error)]
pub enum IoError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The contents do not follow the format.
    #[error("{path}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// The extension names no supported format.
    #[error("{path}: unsupported extension; use {expected}")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What was expected.
        expected: &'static str,
    },
    /// The data read is not a valid cloud.
    #[error("{path}: {source}")]
    Cloud {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: CloudError,
    },
}

impl IoError {
    /// A stable kebab-case code for this error.
    pub fn code(&self) -> &'static str {
        match self {
            IoError::Read { .. } => "file-unreadable",
            IoError::Write { .. } => "file-unwritable",
            IoError::Malformed { .. } => "malformed-input",
            IoError::UnknownFormat { .. } => "unknown-format",
            IoError::Cloud { .. } => "invalid-cloud",
        }
    }
}

/// Record layout of headerless `.bin` files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum BinLayout {
    /// x y z.
    #[default]
    Xyz,
    /// x y z intensity (KITTI velodyne).
    Xyzi,
    /// x y z nx ny nz.
    Xyzn,
}

/// Options for reading clouds.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReadOptions {
    /// Layout for `.bin` inputs.
    pub layout: BinLayout,
    /// What to do with non-finite coordinates.
    pub non_finite: NonFinitePolicy,
}

/// Options for writing clouds.
#[derive(Debug, Clone, Copy, Default)]
pub struct WriteOptions {
    /// Write ASCII PLY instead of binary little-endian.
    pub ascii: bool,
    /// Layout for `.bin` outputs.
    pub layout: BinLayout,
}

/// File formats known by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Stanford PLY.
    Ply,
    /// Headerless float32 records.
    Bin,
    /// Whitespace-separated text.
    Xyz,
    /// Wavefront OBJ (meshes).
    Obj,
    /// Object File Format (meshes).
    Off,
    /// Stereolithography (meshes).
    Stl,
    /// ASPRS LAS.
    Las,
    /// LAS compressed with LASzip.
    Laz,
    /// ASTM E57 (read only).
    E57,
}

/// The format named by `path`'s extension, case-insensitively.
pub fn format_of(path: &Path) -> Option<Format> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    Some(match ext.as_str() {
        "ply" => Format::Ply,
        "bin" => Format::Bin,
        "xyz" | "txt" | "pts" => Format::Xyz,
        "obj" => Format::Obj,
        "off" => Format::Off,
        "stl" => Format::Stl,
        "las" => Format::Las,
        "laz" => Format::Laz,
        "e57" => Format::E57,
        _ => return None,
    })
}

pub(crate) const CLOUD_FORMATS: &str = ".ply, .bin, .xyz, .las, .laz or .e57 (read only)";
pub(crate) const CLOUD_OUTPUTS: &str = ".ply, .bin, .xyz, .las or .laz";
const MESH_FORMATS: &str = ".obj, .off, .stl or .ply with faces";

fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })
}

fn malformed(path: &Path) -> impl FnOnce(String) -> IoError + '_ {
    move |message| IoError::Malformed {
        path: path.to_path_buf(),
        message,
    }
}

/// Reads and validates a point cloud; a mesh file yields its vertices.
pub fn read_cloud(path: &Path, opts: &ReadOptions) -> Result<PointCloud, IoError> {
    let fmt = format_of(path).ok_or_else(|| IoError::UnknownFormat {
        path: path.to_path_buf(),
        expected: CLOUD_FORMATS,
    })?;
    let bytes = read_bytes(path)?;
    let mut cloud = decode_cloud(fmt, &bytes, opts.layout).map_err(malformed(path))?;
    cloud
        .validate(opts.non_finite)
        .map_err(|source| IoError::Cloud {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(cloud)
}

/// Reads feature curves as segments (world coordinates): a PLY with `vertex` and `edge`
/// (`vertex1 vertex2`) elements, as `crease edges` and `training/cadgen` write them.
pub fn read_curves(path: &Path) -> Result<Vec<[glam::Vec3; 2]>, IoError> {
    let p = ply::parse(&read_bytes(path)?).map_err(malformed(path))?;
    // A part with no sharp curve (every edge filleted) has an edge element of 0 entries.
    let Some(edges) = &p.edges else {
        return Err(malformed(path)(
            "no edge element: curves are a PLY with `vertex` and `edge` (vertex1 vertex2)".into(),
        ));
    };
    let n = p.cloud.len();
    let at = |i: u32| p.cloud.world(i as usize).as_vec3();
    edges
        .iter()
        .map(|&[a, b]| {
            if (a as usize) < n && (b as usize) < n {
                Ok([at(a), at(b)])
            } else {
                Err(malformed(path)(format!(
                    "edge ({a}, {b}) names a vertex beyond the {n} vertices"
                )))
            }
        })
        .collect()
}

/// Reads a triangle mesh.
pub fn read_mesh(path: &Path) -> Result<TriMesh, IoError> {
    let fmt = format_of(path).ok_or_else(|| IoError::UnknownFormat {
        path: path.to_path_buf(),
        expected: MESH_FORMATS,
    })?;
    let bytes = read_bytes(path)?;
    let mesh = parse_mesh(fmt, &bytes).map_err(malformed(path))?;
    mesh.check().map_err(malformed(path))?;
    Ok(mesh)
}

fn parse_mesh(fmt: Format, bytes: &[u8]) -> Result<TriMesh, String> {
    match fmt {
        Format::Ply => {
            let p = ply::parse(bytes)?;
            if p.faces.is_empty() {
                return Err("the PLY file has no faces; a mesh needs a face element".into());
            }
            let c = &p.cloud;
            Ok(TriMesh {
                vertices: (0..c.len()).map(|i| c.world(i).as_vec3()).collect(),
                faces: p.faces,
            })
        }
        Format::Obj => obj::parse(bytes),
        Format::Off => off::parse(bytes),
        Format::Stl => stl::parse(bytes),
        Format::Bin | Format::Xyz | Format::Las | Format::Laz | Format::E57 => {
            Err(format!("this format holds no faces; use {MESH_FORMATS}"))
        }
    }
}

/// True when `path` names a mesh format (OBJ, OFF, STL) or a PLY file with faces.
pub fn is_mesh_file(path: &Path) -> bool {
    match format_of(path) {
        Some(Format::Obj | Format::Off | Format::Stl) => true,
        Some(Format::Ply) => {
            std::fs::read(path)
                .ok()
                .and_then(|b| ply::face_count(&b))
                .unwrap_or(0)
                > 0
        }
        _ => false,
    }
}

/// Writes a cloud in the format named by `path`'s extension.
pub fn write_cloud(path: &Path, cloud: &PointCloud, opts: &WriteOptions) -> Result<(), IoError> {
    let fmt = format_of(path).ok_or_else(|| IoError::UnknownFormat {
        path: path.to_path_buf(),
        expected: CLOUD_OUTPUTS,
    })?;
    let bytes = encode_cloud(fmt, cloud, opts).map_err(malformed(path))?;
    write_atomic(path, &bytes)
}

/// Decodes the bytes of a cloud in `fmt` (a mesh format yields its vertices), unvalidated;
/// the one decoder the CLI, the API and the worker share.
pub fn decode_cloud(fmt: Format, bytes: &[u8], layout: BinLayout) -> Result<PointCloud, String> {
    match fmt {
        Format::Ply => ply::parse(bytes).map(|p| p.cloud),
        Format::Bin => bin::parse(bytes, layout),
        Format::Xyz => xyz::parse(bytes),
        Format::Las | Format::Laz => las::parse(bytes),
        Format::E57 => e57::parse(bytes),
        Format::Obj | Format::Off | Format::Stl => {
            parse_mesh(fmt, bytes).map(|m| PointCloud::from_positions(m.vertices))
        }
    }
}

/// Encodes `cloud` in `fmt`; the one encoder the CLI and the API share.
pub fn encode_cloud(
    fmt: Format,
    cloud: &PointCloud,
    opts: &WriteOptions,
) -> Result<Vec<u8>, String> {
    match fmt {
        Format::Ply => Ok(ply::to_bytes(cloud, opts.ascii)),
        Format::Bin => bin::to_bytes(cloud, opts.layout),
        Format::Xyz => xyz::to_bytes(cloud),
        Format::Las => las::to_bytes(cloud, false),
        Format::Laz => las::to_bytes(cloud, true),
        _ => Err(format!("clouds are written as {CLOUD_OUTPUTS}")),
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it, so a crash never
/// leaves a half-written output.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    use std::io::Write;
    let err = |source| IoError::Write {
        path: path.to_path_buf(),
        source,
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(err)?;
    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}
