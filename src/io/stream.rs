//! Chunked reading and writing, so that `crease info` and `crease convert` run in bounded
//! memory on scanner files of any size: LAS/LAZ stream in chunks of at most
//! [`las::CHUNK`] points, E57 one scan at a time, binary PLY vertices and `.bin` records
//! [`CHUNK`] at a time; other formats are read whole (one chunk).

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use super::bin::BinChunks;
use super::e57::{E57Chunks, E57Info};
use super::las::{self, LasChunks, LasInfo, LasSink};
use super::ply::PlyChunks;
use super::{bin, format_of, ply, xyz, Format, IoError, ReadOptions, WriteOptions};
use glam::DVec3;

use crate::core::cloud::{PointCloud, Quantum};

/// Facts a scanner format's header gives before any point is read.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum HeaderFacts {
    /// A LAS/LAZ header.
    Las(LasInfo),
    /// An E57 file's scans.
    E57(E57Info),
}

/// Points per chunk of a streamed PLY or `.bin` file.
pub const CHUNK: usize = 262_144;

enum Inner {
    Las(Box<LasChunks>),
    Ply(Box<PlyChunks>),
    Bin(Box<BinChunks>),
    E57(Box<E57Chunks<BufReader<File>>>),
    Whole(Option<PointCloud>),
}

/// A cloud read chunk by chunk; every chunk is validated and shares one georef.
pub struct Source {
    path: PathBuf,
    opts: ReadOptions,
    inner: Inner,
}

impl Source {
    /// Opens `path` (format by extension) and reads its header. PLY and `.bin` files are read
    /// whole, so a LAS output's grid spans the whole cloud (see [`Source::open_chunked`]).
    pub fn open(path: &Path, opts: &ReadOptions) -> Result<Self, IoError> {
        Self::open_with(path, opts, false)
    }

    /// Like [`Source::open`], but binary PLY vertices (see [`PlyChunks`]) and `.bin` records
    /// come [`CHUNK`] at a time too: for readers that never hold the cloud.
    pub fn open_chunked(path: &Path, opts: &ReadOptions) -> Result<Self, IoError> {
        Self::open_with(path, opts, true)
    }

    fn open_with(path: &Path, opts: &ReadOptions, chunked: bool) -> Result<Self, IoError> {
        let malformed = |message: String| IoError::Malformed {
            path: path.to_path_buf(),
            message,
        };
        let fmt = format_of(path).ok_or_else(|| IoError::UnknownFormat {
            path: path.to_path_buf(),
            expected: super::CLOUD_FORMATS,
        })?;
        let exists = || {
            std::fs::metadata(path)
                .map(|_| ())
                .map_err(|source| IoError::Read {
                    path: path.to_path_buf(),
                    source,
                })
        };
        let inner = match fmt {
            Format::Las | Format::Laz => {
                exists()?;
                Inner::Las(Box::new(LasChunks::open(path).map_err(malformed)?))
            }
            Format::E57 => {
                exists()?;
                Inner::E57(Box::new(E57Chunks::open(path).map_err(malformed)?))
            }
            Format::Ply if chunked => {
                exists()?;
                match PlyChunks::open(path).map_err(malformed)? {
                    Some(p) => Inner::Ply(Box::new(p)),
                    None => Inner::Whole(Some(super::read_cloud(path, opts)?)),
                }
            }
            Format::Bin if chunked => {
                exists()?;
                Inner::Bin(Box::new(
                    BinChunks::open(path, opts.layout).map_err(malformed)?,
                ))
            }
            _ => Inner::Whole(Some(super::read_cloud(path, opts)?)),
        };
        Ok(Self {
            path: path.to_path_buf(),
            opts: *opts,
            inner,
        })
    }

    /// The header facts of LAS/LAZ and E57 files.
    pub fn header(&self) -> Option<HeaderFacts> {
        match &self.inner {
            Inner::Las(l) => Some(HeaderFacts::Las(l.info())),
            Inner::E57(e) => Some(HeaderFacts::E57(e.info())),
            _ => None,
        }
    }

    /// Points the header announces (records, for E57), when the format says.
    pub fn announced(&self) -> Option<u64> {
        match &self.inner {
            Inner::Las(l) => Some(l.len()),
            Inner::E57(e) => Some(e.records()),
            Inner::Ply(p) => Some(p.count() as u64),
            Inner::Bin(b) => Some(b.count() as u64),
            Inner::Whole(c) => c.as_ref().map(|c| c.len() as u64),
        }
    }

    /// Whether every point carries a normal, as far as the header says; `None` for a source
    /// that does not say without reading points (LAS, E57, a cloud read whole).
    pub fn has_normals(&self) -> Option<bool> {
        match &self.inner {
            Inner::Ply(p) => Some(p.has_normals()),
            Inner::Bin(b) => Some(b.has_normals()),
            Inner::Whole(c) => c.as_ref().map(|c| c.normals.is_some()),
            Inner::Las(_) | Inner::E57(_) => None,
        }
    }

    /// The whole cloud of a source that is read whole, not yet taken by
    /// [`Source::next_chunk`]; `None` for one that streams.
    pub fn into_whole(self) -> Option<PointCloud> {
        match self.inner {
            Inner::Whole(c) => c,
            _ => None,
        }
    }

    /// True when the file is read in chunks rather than whole.
    pub fn streams(&self) -> bool {
        !matches!(self.inner, Inner::Whole(_))
    }

    /// The LAS grid step (world units) for outputs of a source that streams in several chunks
    /// without a grid of its own: E57, in metres by its standard, gets 10 µm (an i32 then
    /// reaches ±21 km from the first point).
    pub fn grid_step(&self) -> Option<f64> {
        matches!(self.inner, Inner::E57(_)).then_some(1e-5)
    }

    /// The LAS/LAZ reader, for a lossless record copy.
    pub fn as_las(&mut self) -> Option<&mut LasChunks> {
        match &mut self.inner {
            Inner::Las(l) => Some(l),
            _ => None,
        }
    }

    /// The next chunk, validated; `Ok(None)` at the end.
    pub fn next_chunk(&mut self) -> Result<Option<PointCloud>, IoError> {
        let malformed = |message: String| IoError::Malformed {
            path: self.path.clone(),
            message,
        };
        let chunk = match &mut self.inner {
            Inner::Las(l) => l.next_chunk().map_err(malformed)?,
            Inner::E57(e) => e.next_chunk().map_err(malformed)?,
            Inner::Ply(p) => p.next_chunk(CHUNK).map_err(malformed)?,
            Inner::Bin(b) => b.next_chunk(CHUNK).map_err(malformed)?,
            Inner::Whole(c) => return Ok(c.take()),
        };
        let Some(mut chunk) = chunk else {
            return Ok(None);
        };
        chunk
            .validate(self.opts.non_finite)
            .map_err(|source| IoError::Cloud {
                path: self.path.clone(),
                source,
            })?;
        Ok(Some(chunk))
    }
}

enum SinkKind {
    Las(Box<LasSink<BufWriter<File>>>),
    /// PLY rows go to a body file; the header (which needs the count) is written at the end.
    Ply {
        body: BufWriter<File>,
        body_path: PathBuf,
        template: PointCloud,
        rows: usize,
        ascii: bool,
    },
    Rows(BufWriter<File>),
}

/// A cloud written chunk by chunk to a temporary file, renamed into place by
/// [`Sink::finish`], so a crash never leaves a half-written output.
pub struct Sink {
    path: PathBuf,
    tmp: PathBuf,
    fmt: Format,
    opts: WriteOptions,
    grid_step: Option<f64>,
    kind: Option<SinkKind>,
}

fn tmp_beside(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{tag}{}", std::process::id()))
}

impl Sink {
    /// A sink for `path` in the format its extension names.
    pub fn create(path: &Path, opts: &WriteOptions) -> Result<Self, IoError> {
        let fmt = format_of(path)
            .filter(|f| {
                matches!(
                    f,
                    Format::Ply | Format::Bin | Format::Xyz | Format::Las | Format::Laz
                )
            })
            .ok_or_else(|| IoError::UnknownFormat {
                path: path.to_path_buf(),
                expected: super::CLOUD_OUTPUTS,
            })?;
        // A missing folder is found now, not after the work that fills the sink.
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                return Err(IoError::Write {
                    path: path.to_path_buf(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!(
                            "the folder {} does not exist; create it first",
                            dir.display()
                        ),
                    ),
                });
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            tmp: tmp_beside(path, "tmp"),
            fmt,
            opts: *opts,
            grid_step: None,
            kind: None,
        })
    }

    /// The LAS grid step to use when the chunks have no grid (see [`Source::grid_step`]).
    pub fn with_grid_step(mut self, step: Option<f64>) -> Self {
        self.grid_step = step;
        self
    }

    fn write_err(&self, source: std::io::Error) -> IoError {
        IoError::Write {
            path: self.path.clone(),
            source,
        }
    }

    fn malformed(&self, message: String) -> IoError {
        IoError::Malformed {
            path: self.path.clone(),
            message,
        }
    }

    fn open(&self, chunk: &PointCloud) -> Result<SinkKind, IoError> {
        let file = |p: &Path| File::create(p).map_err(|e| self.write_err(e));
        Ok(match self.fmt {
            Format::Las | Format::Laz => {
                let grid = self.grid_step.map(|step| Quantum {
                    scale: DVec3::splat(step),
                    offset: chunk.georef.map_or(DVec3::ZERO, |g| g.origin),
                });
                let layout = las::Layout::with_grid(chunk, self.fmt == Format::Laz, grid)
                    .map_err(|m| self.malformed(m))?;
                let w = las::file_writer(file(&self.tmp)?);
                SinkKind::Las(Box::new(
                    LasSink::new(w, layout).map_err(|m| self.malformed(m))?,
                ))
            }
            Format::Ply => {
                let body_path = tmp_beside(&self.path, "body");
                SinkKind::Ply {
                    body: BufWriter::new(file(&body_path)?),
                    body_path,
                    // The header needs the columns only; a copy of the rows would be held to the end.
                    template: chunk.empty_like(),
                    rows: 0,
                    ascii: self.opts.ascii,
                }
            }
            _ => SinkKind::Rows(BufWriter::new(file(&self.tmp)?)),
        })
    }

    /// Appends `chunk`; every chunk must have the first one's columns.
    pub fn write(&mut self, chunk: &PointCloud) -> Result<(), IoError> {
        if self.kind.is_none() {
            self.kind = Some(self.open(chunk)?);
        }
        let (fmt, opts) = (self.fmt, self.opts);
        let result = match self.kind.as_mut() {
            Some(SinkKind::Las(s)) => s.write(chunk).map_err(Err),
            Some(SinkKind::Ply {
                body, rows, ascii, ..
            }) => {
                *rows += chunk.len();
                body.write_all(&ply::rows(chunk, *ascii)).map_err(Ok)
            }
            Some(SinkKind::Rows(w)) => {
                let bytes = match fmt {
                    Format::Bin => bin::to_bytes(chunk, opts.layout),
                    _ => xyz::to_bytes(chunk),
                };
                match bytes {
                    Ok(b) => w.write_all(&b).map_err(Ok),
                    Err(m) => Err(Err(m)),
                }
            }
            None => Ok(()),
        };
        result.map_err(|e| match e {
            Ok(io) => self.write_err(io),
            Err(m) => self.malformed(m),
        })
    }

    /// Completes the file and renames it into place.
    pub fn finish(mut self) -> Result<(), IoError> {
        let kind = match self.kind.take() {
            Some(k) => k,
            None => self.open(&PointCloud::default())?,
        };
        let io = |e| IoError::Write {
            path: self.path.clone(),
            source: e,
        };
        match kind {
            SinkKind::Las(s) => {
                let w = s.finish().map_err(|m| self.malformed(m))?;
                let f = w.into_inner().map_err(|e| io(e.into_error()))?;
                f.sync_all().map_err(io)?;
            }
            SinkKind::Ply {
                body,
                body_path,
                template,
                rows,
                ascii,
            } => {
                let body_file = body.into_inner().map_err(|e| io(e.into_error()))?;
                drop(body_file);
                let mut out = BufWriter::new(File::create(&self.tmp).map_err(io)?);
                out.write_all(&ply::header(&template, rows, ascii))
                    .map_err(io)?;
                let mut body = File::open(&body_path).map_err(io)?;
                std::io::copy(&mut body, &mut out).map_err(io)?;
                let f = out.into_inner().map_err(|e| io(e.into_error()))?;
                f.sync_all().map_err(io)?;
                let _ = std::fs::remove_file(&body_path);
            }
            SinkKind::Rows(w) => {
                let f = w.into_inner().map_err(|e| io(e.into_error()))?;
                f.sync_all().map_err(io)?;
            }
        }
        std::fs::rename(&self.tmp, &self.path).map_err(io)
    }
}

impl Drop for Sink {
    fn drop(&mut self) {
        // An unfinished sink leaves nothing behind.
        if self.kind.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
            let _ = std::fs::remove_file(tmp_beside(&self.path, "body"));
        }
    }
}
