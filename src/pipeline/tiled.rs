//! The `upsample` stage on a cloud read from its file tile by tile, so that peak memory does
//! not grow with the cloud: the input is streamed three times (copied to the output and
//! sampled; counted on a grid; split into tile files, each tile with a halo of neighbours),
//! then every tile is upsampled alone and the new points are merged back into seed order.
//! Each seed sees the same neighbours, δ and random choices as in the whole cloud, so the
//! output is the one [`super::upsample_streamed`] writes.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;

use super::PipelineError;
use crate::core::cloud::PointCloud;
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::spatial::{DeltaSample, KdTree};
use crate::core::tiles::{CountGrid, Tiles};
use crate::features::infer::Model;
use crate::features::upsample::{self, Batches, Params};
use crate::io::stream::Source;
use crate::io::IoError;

/// Points per tile at most (a tile's halo adds to it): what one tile holds in memory.
pub const TILE_POINTS: u64 = 100_000;
/// Most tiles (so open files stay few); a larger cloud gets larger tiles.
const MAX_TILES: u64 = 400;
/// Halo beyond the map radius, in δ: the reach of the 30 neighbours of a normal (about 6.2δ on
/// a uniform sample) with room for uneven density.
const HALO_REACH: f32 = 10.0;
/// Points sampled to estimate δ before the tiles exist.
const SAMPLE: usize = 100_000;
/// Tries with a wider halo when many normals' neighbours reached past it.
const TRIES: usize = 4;
/// Bytes of a point's tile record: index, position, normal.
const RECORD: usize = 4 + 24;

/// What a tiled run did.
#[derive(Debug, Clone, Default)]
pub struct Tiled {
    /// Input points.
    pub points: u64,
    /// Tiles of the last try.
    pub tiles: usize,
    /// Points written to the tiles, halos included.
    pub tiled_points: u64,
    /// Halo width of the last try, in δ.
    pub halo: f32,
    /// Tries (a try is repeated with a wider halo when a neighbourhood reached past it).
    pub tries: usize,
    /// New points.
    pub new_points: u64,
    /// Points near a tile whose normal's neighbours reached past its halo (isolated points):
    /// their normals, and the new points near them, may differ from a whole-cloud run.
    pub short: u64,
}

/// Hands the heap's free pages back to the system between tiles, so that a finished tile's
/// freed buffers do not stay mapped.
fn release_freed() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim takes no pointer; it only returns free heap pages to the system.
    unsafe {
        libc::malloc_trim(0);
    }
}

fn scratch_err(path: &Path) -> impl Fn(std::io::Error) -> IoError + '_ {
    move |source| IoError::Write {
        path: path.to_path_buf(),
        source,
    }
}

fn put(w: &mut impl Write, id: u32, p: Vec3, n: Vec3) -> std::io::Result<()> {
    let mut b = [0u8; RECORD];
    b[..4].copy_from_slice(&id.to_le_bytes());
    for (k, v) in p.to_array().into_iter().chain(n.to_array()).enumerate() {
        b[4 + 4 * k..8 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    w.write_all(&b)
}

/// The next record, or `None` at the end of the file.
fn get(r: &mut impl Read) -> std::io::Result<Option<(u32, Vec3, Vec3)>> {
    let mut b = [0u8; RECORD];
    match r.read_exact(&mut b) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let f = |k: usize| f32::from_le_bytes([b[4 + 4 * k], b[5 + 4 * k], b[6 + 4 * k], b[7 + 4 * k]]);
    Ok(Some((
        u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        Vec3::new(f(0), f(1), f(2)),
        Vec3::new(f(3), f(4), f(5)),
    )))
}

/// One tile read back: every point in global index order.
struct Tile {
    ids: Vec<u32>,
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
}

fn read_tile(path: &Path) -> std::io::Result<Tile> {
    let len = std::fs::metadata(path)?.len() as usize / RECORD;
    let mut r = BufReader::with_capacity(1 << 16, File::open(path)?);
    let mut t = Tile {
        ids: Vec::with_capacity(len),
        positions: Vec::with_capacity(len),
        normals: Vec::with_capacity(len),
    };
    while let Some((id, p, n)) = get(&mut r)? {
        t.ids.push(id);
        t.positions.push(p);
        t.normals.push(n);
    }
    Ok(t)
}

/// The exact median of the f32 values (all ≥ 0) in `path`, as `spatial::delta` takes it (the
/// value at rank n/2): a radix select over the bits, two reads of the file.
fn median_of(path: &Path, n: u64) -> std::io::Result<f32> {
    let read = |f: &mut dyn FnMut(u32)| -> std::io::Result<()> {
        let mut r = BufReader::with_capacity(1 << 16, File::open(path)?);
        let mut b = [0u8; 4];
        loop {
            match r.read_exact(&mut b) {
                Ok(()) => f(u32::from_le_bytes(b)),
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
                Err(e) => return Err(e),
            }
        }
    };
    let rank = n / 2;
    let mut hi = vec![0u64; 1 << 16];
    read(&mut |v| hi[(v >> 16) as usize] += 1)?;
    let (mut top, mut below) = (0usize, 0u64);
    for (k, &c) in hi.iter().enumerate() {
        if below + c > rank {
            top = k;
            break;
        }
        below += c;
    }
    let mut lo = vec![0u64; 1 << 16];
    read(&mut |v| {
        if (v >> 16) as usize == top {
            lo[(v & 0xffff) as usize] += 1
        }
    })?;
    let mut seen = below;
    for (k, &c) in lo.iter().enumerate() {
        if seen + c > rank {
            return Ok(f32::from_bits(((top as u32) << 16) | k as u32));
        }
        seen += c;
    }
    Ok(0.0)
}

/// True when `src` is worth reading in tiles of `max_tile` points (0: never): it streams,
/// holds more points than a tile (and at most `u32::MAX`) and carries normals. A cloud without
/// them is read whole, so that its normals are oriented over the whole surface. Reads the
/// first chunk only when the header does not say whether there are normals.
pub fn worth_tiling(src: &mut Source, max_tile: u64) -> Result<bool, IoError> {
    if max_tile == 0
        || !src.streams()
        || src
            .announced()
            .is_none_or(|n| n <= max_tile || n > u32::MAX as u64)
    {
        return Ok(false);
    }
    Ok(match src.has_normals() {
        Some(has) => has,
        None => src.next_chunk()?.is_some_and(|c| c.normals.is_some()),
    })
}

/// Streams the source `open` gives (each call a fresh read of the same file, with normals),
/// upsamples it tile by tile with scratch files under `scratch` (a folder that exists), and
/// hands `emit` the input first (as read) and then the new points in seed order, with the
/// input's columns (0 for the new points). `max_tile` bounds a tile's points.
pub fn upsample<E: From<PipelineError> + From<IoError>>(
    open: impl Fn() -> Result<Source, IoError>,
    params: &Params,
    model: &Model,
    max_tile: u64,
    scratch: &Path,
    progress: &Progress,
    mut emit: impl FnMut(&PointCloud) -> Result<(), E>,
) -> Result<Tiled, E> {
    let cancelled = || -> Result<(), E> {
        if progress.is_cancelled() {
            Err(PipelineError::Cancelled.into())
        } else {
            Ok(())
        }
    };
    // Read 1: the input goes out as it is read; the box and a sample for δ.
    let mut src = open()?;
    let total = src.announced().unwrap_or(0).max(1) as f32;
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    let mut sample = DeltaSample::new(SAMPLE);
    let mut n = 0u64;
    let mut template = None;
    while let Some(chunk) = src.next_chunk()? {
        if chunk.normals.is_none() {
            return Err(PipelineError::BadPipeline(
                "a tiled upsample needs the input's normals; compute them with `crease normals`"
                    .into(),
            )
            .into());
        }
        template.get_or_insert_with(|| chunk.empty_like());
        for p in &chunk.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
            sample.push(*p);
            n += 1;
        }
        emit(&chunk)?;
        progress.report("upsample: reading", n as f32 / total);
        cancelled()?;
    }
    let template = template.unwrap_or_default();
    if n < upsample::MIN_POINTS as u64 {
        return Err(PipelineError::TooFewPoints {
            stage: "upsample",
            need: upsample::MIN_POINTS,
            have: n as usize,
        }
        .into());
    }
    let d_est = sample.delta();
    drop(sample);
    release_freed();
    // Read 2: the counts that place the tiles.
    let mut grid = CountGrid::new(lo, hi);
    let mut src = open()?;
    while let Some(chunk) = src.next_chunk()? {
        chunk.positions.iter().for_each(|p| grid.add(*p));
    }
    let tiles = Tiles::plan(grid, max_tile.max(n.div_ceil(MAX_TILES)));
    let radius = params.mode.radius();
    let mut halo_d = radius + HALO_REACH;
    let mut report = Tiled {
        points: n,
        tiles: tiles.boxes.len(),
        ..Default::default()
    };
    let err = scratch_err(scratch);
    let tile_path = |t: usize| scratch.join(format!("tile{t}.bin"));
    let new_path = |t: usize| scratch.join(format!("new{t}.bin"));
    let mut d_exact: Option<f32> = None;
    for attempt in 1..=TRIES {
        report.tries = attempt;
        report.halo = halo_d;
        let halo = halo_d * d_exact.unwrap_or(d_est);
        // Read 3: each point to the tile that owns it and to the tiles whose halo holds it.
        let mut files = (0..tiles.boxes.len())
            .map(|t| File::create(tile_path(t)).map(|f| BufWriter::with_capacity(1 << 16, f)))
            .collect::<std::io::Result<Vec<_>>>()
            .map_err(&err)?;
        let mut src = open()?;
        let mut id = 0u32;
        report.tiled_points = 0;
        while let Some(chunk) = src.next_chunk()? {
            let nrm = chunk.normals.as_deref().unwrap_or_default();
            for (p, q) in chunk.positions.iter().zip(nrm) {
                let mut res = Ok(());
                tiles.near(*p, halo, |t| {
                    if res.is_ok() {
                        res = put(&mut files[t], id, *p, *q);
                        report.tiled_points += 1;
                    }
                });
                res.map_err(&err)?;
                id += 1;
            }
            cancelled()?;
        }
        for f in files {
            f.into_inner()
                .map_err(|e| err(e.into_error()))?
                .sync_all()
                .map_err(&err)?;
        }
        let owned = |t: usize, tile: &Tile| -> Vec<u32> {
            (0..tile.ids.len() as u32)
                .filter(|&i| tiles.owner(tile.positions[i as usize]) == t)
                .collect()
        };
        // δ once: the median nearest-neighbour distance of the owned points.
        let d = match d_exact {
            Some(d) => d,
            None => {
                let dist_path = scratch.join("nn.bin");
                let mut w = BufWriter::new(File::create(&dist_path).map_err(&err)?);
                for t in 0..tiles.boxes.len() {
                    let tile = read_tile(&tile_path(t)).map_err(&err)?;
                    let tree = KdTree::new(&tile.positions);
                    for i in owned(t, &tile) {
                        let p = tile.positions[i as usize];
                        let nn = tree.knn(p, 2).get(1).map_or(0.0, |r| r.1.sqrt());
                        w.write_all(&nn.to_le_bytes()).map_err(&err)?;
                    }
                    drop((tile, tree));
                    release_freed();
                    progress.report(
                        "upsample: spacing",
                        (t + 1) as f32 / tiles.boxes.len() as f32,
                    );
                    cancelled()?;
                }
                w.into_inner()
                    .map_err(|e| err(e.into_error()))?
                    .sync_all()
                    .map_err(&err)?;
                let d = median_of(&dist_path, n).map_err(&err)?;
                let _ = std::fs::remove_file(&dist_path);
                d_exact = Some(d);
                // The estimate may have been short: the halo is measured again in true δ.
                if halo < halo_d * d {
                    halo_d = halo / d.max(f32::MIN_POSITIVE);
                    report.halo = halo_d;
                }
                d
            }
        };
        // Every tile alone. Once more than 1 in 1,000 of the cloud's normals had neighbours
        // past their tile's halo (uneven density), the run goes round again with a wider halo;
        // fewer (isolated points, whose neighbours are far in any halo) are counted.
        let mut again = false;
        report.new_points = 0;
        report.short = 0;
        for t in 0..tiles.boxes.len() {
            let tile = read_tile(&tile_path(t)).map_err(&err)?;
            let tree = KdTree::new(&tile.positions);
            let nr = normals::pca_toward_reach(
                &tile.positions,
                &tree,
                normals::DEFAULT_K,
                &tile.normals,
                &Progress::hidden(),
            );
            let (lo_t, hi_t) = tiles.boxes[t];
            let map_reach = (radius + 1.0) * d;
            let short = tile
                .positions
                .iter()
                .zip(&nr)
                .filter(|(p, (_, reach))| {
                    let outside = (lo_t - **p).max(**p - hi_t).max(Vec3::ZERO).length();
                    outside <= map_reach && *reach > tiles.depth(t, **p, halo)
                })
                .count() as u64;
            report.short += short;
            if attempt < TRIES && report.short * 1000 > n {
                again = true;
                break;
            }
            let nrm: Vec<Vec3> = nr.into_iter().map(|(n, _)| n).collect();
            let seeds = owned(t, &tile);
            let batches = Batches::new(&tile.positions, &nrm, &tree, d, params, model, progress)
                .map_err(PipelineError::from)?
                .tile(&seeds, &tile.ids);
            let mut w = BufWriter::with_capacity(1 << 16, File::create(new_path(t)).map_err(&err)?);
            for b in batches {
                let b = b.map_err(PipelineError::from)?;
                for ((p, q), s) in b.positions.iter().zip(&b.normals).zip(&b.seeds) {
                    put(&mut w, *s, *p, *q).map_err(&err)?;
                }
                report.new_points += b.positions.len() as u64;
            }
            w.flush().map_err(&err)?;
            drop((tile, tree, nrm, seeds));
            release_freed();
            cancelled()?;
            progress.report("upsample: tiles", (t + 1) as f32 / tiles.boxes.len() as f32);
        }
        if !again {
            break;
        }
        halo_d *= 1.5;
    }
    // The merge: every tile's new points are in seed order, and each seed is in one tile.
    let mut readers = (0..tiles.boxes.len())
        .map(|t| File::open(new_path(t)).map(|f| BufReader::with_capacity(1 << 16, f)))
        .collect::<std::io::Result<Vec<_>>>()
        .map_err(&err)?;
    let mut heads: Vec<Option<(u32, Vec3, Vec3)>> = Vec::with_capacity(readers.len());
    let mut heap = BinaryHeap::new();
    for (t, r) in readers.iter_mut().enumerate() {
        let h = get(r).map_err(&err)?;
        if let Some((s, ..)) = h {
            heap.push(Reverse((s, t)));
        }
        heads.push(h);
    }
    let chunk_points = upsample::BATCH * 16;
    let mut chunk = template.clone();
    let (mut ps, mut ns) = (
        Vec::with_capacity(chunk_points),
        Vec::with_capacity(chunk_points),
    );
    while let Some(Reverse((s, t))) = heap.pop() {
        while let Some((s2, p, q)) = heads[t] {
            if s2 != s {
                break;
            }
            ps.push(p);
            ns.push(q);
            heads[t] = get(&mut readers[t]).map_err(&err)?;
        }
        if let Some((s2, ..)) = heads[t] {
            heap.push(Reverse((s2, t)));
        }
        if ps.len() >= chunk_points {
            chunk.append(&ps, &ns);
            emit(&chunk)?;
            chunk = template.clone();
            ps.clear();
            ns.clear();
        }
    }
    if !ps.is_empty() {
        chunk.append(&ps, &ns);
        emit(&chunk)?;
    }
    cancelled()?;
    Ok(report)
}

/// A scratch folder beside `output`, removed with everything in it when dropped.
pub struct Scratch(PathBuf);

impl Scratch {
    /// Creates `.NAME.tilesPID/` beside `output`.
    pub fn beside(output: &Path) -> Result<Self, IoError> {
        let name = output
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let dir = output.with_file_name(format!(".{name}.tiles{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|source| IoError::Write {
            path: dir.clone(),
            source,
        })?;
        Ok(Self(dir))
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::cloud::AttrData;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;
    use crate::io::ReadOptions;
    use crate::pipeline::{upsample_streamed, upsample_tiled, Stage};

    /// What a caller of a tiled run returns: its pipeline's or its files' error.
    #[derive(Debug)]
    #[allow(dead_code)]
    enum Failed {
        Pipeline(PipelineError),
        Io(IoError),
    }
    impl From<PipelineError> for Failed {
        fn from(e: PipelineError) -> Self {
            Failed::Pipeline(e)
        }
    }
    impl From<IoError> for Failed {
        fn from(e: IoError) -> Self {
            Failed::Io(e)
        }
    }

    fn gather(first: PointCloud, rest: Vec<PointCloud>) -> PointCloud {
        let mut all = first;
        for c in rest {
            all.concat(c).unwrap();
        }
        all
    }

    #[test]
    fn a_cloud_upsampled_in_tiles_is_the_cloud_upsampled_whole() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = sample_uniform(&shapes::torus(1.0, 0.4, 48, 24), 4_000, 5);
        let tag: Vec<u32> = (0..c.len() as u32).collect();
        c.set_attribute("tag", AttrData::U32(tag)).unwrap();
        let path = dir.path().join("in.ply");
        std::fs::write(&path, crate::io::ply::to_bytes(&c, false)).unwrap();
        let read = ReadOptions::default();
        let open = || Source::open_chunked(&path, &read);
        let p = Progress::hidden();
        for spec in [
            r#"{"stage":"upsample","factor":3}"#,
            r#"{"stage":"upsample","mode":"even"}"#,
        ] {
            let up: Stage = serde_json::from_str(spec).unwrap();
            let whole_in = crate::io::read_cloud(&path, &read).unwrap();
            let mut chunks = Vec::new();
            let whole_ran = upsample_streamed(whole_in.clone(), &up, &p, |ch| {
                chunks.push(ch.clone());
                Ok::<(), PipelineError>(())
            })
            .unwrap();
            let whole = gather(chunks.remove(0), chunks);
            let scratch = dir.path().join("tiles");
            std::fs::create_dir_all(&scratch).unwrap();
            let mut chunks = Vec::new();
            let (r, ran) = upsample_tiled(open, &up, 600, &scratch, &p, |ch| {
                chunks.push(ch.clone());
                Ok::<(), Failed>(())
            })
            .unwrap();
            // A job records the same run either way.
            assert_eq!(ran, whole_ran);
            assert!(r.tiles >= 6, "{r:?}");
            assert_eq!((r.tries, r.short), (1, 0), "{r:?}");
            assert!(r.tiled_points > r.points, "tiles have halos: {r:?}");
            // The input goes out first, as read.
            assert_eq!(chunks[0].positions, whole_in.positions);
            let tiled = gather(chunks.remove(0), chunks);
            assert_eq!(r.new_points as usize, whole.len() - whole_in.len());
            assert_eq!(tiled.positions, whole.positions, "{spec}");
            assert_eq!(tiled.normals, whole.normals, "{spec}");
            assert_eq!(tiled.attributes, whole.attributes, "{spec}");
        }
    }

    #[test]
    fn an_isolated_point_is_counted_and_does_not_stop_a_tiled_run() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = sample_uniform(&shapes::icosphere(1.0, 3), 3_000, 6);
        c.positions.push(Vec3::splat(4.0));
        c.normals.as_mut().unwrap().push(Vec3::Z);
        let path = dir.path().join("in.bin");
        let layout = crate::io::BinLayout::Xyzn;
        std::fs::write(&path, crate::io::bin::to_bytes(&c, layout).unwrap()).unwrap();
        let read = ReadOptions {
            layout,
            ..Default::default()
        };
        let up: Stage = serde_json::from_str(r#"{"stage":"upsample","factor":2}"#).unwrap();
        let mut points = 0;
        let (r, _) = upsample_tiled(
            || Source::open_chunked(&path, &read),
            &up,
            500,
            dir.path(),
            &Progress::hidden(),
            |ch| {
                points += ch.len();
                Ok::<(), Failed>(())
            },
        )
        .unwrap();
        assert_eq!(points, 2 * c.len());
        assert_eq!(r.tries, 1, "{r:?}");
        assert!(r.short >= 1, "{r:?}");
    }

    #[test]
    fn the_median_of_a_file_is_the_value_at_rank_half() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.bin");
        let mut v: Vec<f32> = (0..1001)
            .map(|i| ((i * 7919) % 1001) as f32 * 0.37)
            .collect();
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        std::fs::write(&path, bytes).unwrap();
        let got = median_of(&path, v.len() as u64).unwrap();
        v.sort_by(f32::total_cmp);
        assert_eq!(got, v[v.len() / 2]);
    }
}
