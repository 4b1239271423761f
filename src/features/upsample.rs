//! Point cloud super-resolution by heightmap translation (thesis §5.2): each input point's
//! sparse heightmap (§5.2.1.1) goes through an image network (ONNX) that returns the dense
//! heightmap of the surface in the same frame; new points are read off that map in the middle
//! of the frame, with normals from its gradient (§5.2.2).
//!
//! The three modes of §5.2.3 place a fixed grid per point (their pixel pattern on a 64-pixel
//! map, read from the model's map by bilinear interpolation whatever its size). A requested
//! factor instead fills each point's own cell (the part of its tangent plane nearer to it than
//! to its neighbours) with factor − 1 new points spread by farthest-point selection, so the
//! total is exact and neighbours do not pile up points.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::core::progress::Progress;
use crate::core::spatial::{self, KdTree};
use crate::features::crease_distance;
use crate::features::infer::{InferError, Model};
use crate::local::heightmap::{self, Frame, HeightmapParams, Scratch, MAX_NEIGHBOURS_SPARSE};
use crate::local::representation::Cloud;

/// The default super-resolution model.
pub const DEFAULT_MODEL: &str = "upsample-unet";
/// Fewest input points the upsampler accepts.
pub const MIN_POINTS: usize = 50;
/// Largest total factor.
pub const MAX_FACTOR: usize = 256;
/// Seeds per inference batch. The runtime's memory grows with it (peak RSS 924 MB at 1,024,
/// 269 MB at 256, 110 MB at 64 on 20,000 points at 4×) and 256 was the fastest
/// (docs/results.md).
pub const BATCH: usize = 256;
/// Neighbours whose projections bound a seed's cell.
const CELL_NEIGHBOURS: usize = 10;
/// Half side of the square a cell is clipped to, in δ (open borders of a scan stay bounded).
const CELL_REACH: f32 = 1.0;
/// Radius of the disc a cell is clipped to, in mean distances to the 6 nearest neighbours.
const CELL_DISC: f32 = 0.6;

/// The sampling patterns of thesis §5.2.3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// r = 4δ, central 8×8 pixels at stride 2: 16 new points per input point.
    #[default]
    Smooth,
    /// r = 8δ, central 8×8 pixels at stride 2: 16 new points per point, the most even.
    Even,
    /// r = 4δ, central 16×16 pixels at stride 1: 256 new points per point.
    Superdense,
}

impl Mode {
    /// Heightmap radius r, in δ.
    pub fn radius(self) -> f32 {
        match self {
            Mode::Smooth | Mode::Superdense => 4.0,
            Mode::Even => 8.0,
        }
    }

    /// Points per side of the central grid and their spacing, in δ (64-pixel maps of side 2r).
    fn grid(self) -> (usize, f32) {
        let (central, stride) = match self {
            Mode::Smooth | Mode::Even => (8, 2),
            Mode::Superdense => (16, 1),
        };
        (central / stride, stride as f32 * 2.0 * self.radius() / 64.0)
    }

    /// New points per input point.
    pub fn per_point(self) -> usize {
        let (m, _) = self.grid();
        m * m
    }
}

/// Settings of one run.
#[derive(Debug, Clone, Copy)]
pub struct Params {
    /// Sampling pattern (its radius is used by the factor mode too).
    pub mode: Mode,
    /// Exact total: the output holds `factor` × the input's points, the input's included.
    pub factor: Option<usize>,
}

/// New points after the input's, each with its normal and the input point it came from.
#[derive(Debug, Default)]
pub struct Upsampled {
    /// Positions of the new points.
    pub positions: Vec<Vec3>,
    /// Unit normals from the dense map's gradient, on the side of the seed's normal.
    pub normals: Vec<Vec3>,
    /// Index of the input point whose map each new point was read from.
    pub seeds: Vec<u32>,
}

/// A predicted dense map with its frame; heights are h/r + 1.
struct DenseMap<'a> {
    frame: Frame,
    radius: f32,
    size: usize,
    values: &'a [f32],
}

impl DenseMap<'_> {
    /// Bilinear height/r + 1 at (u, v) in units of r.
    fn at(&self, u: f32, v: f32) -> f32 {
        let k = self.size;
        let half = k as f32 * 0.5;
        let (pu, pv) = (
            ((u + 1.0) * half - 0.5).clamp(0.0, (k - 1) as f32),
            ((v + 1.0) * half - 0.5).clamp(0.0, (k - 1) as f32),
        );
        let (a0, b0) = ((pu as usize).min(k - 2), (pv as usize).min(k - 2));
        let (fu, fv) = (pu - a0 as f32, pv - b0 as f32);
        let m = |a: usize, b: usize| self.values[b * k + a];
        let top = m(a0, b0) * (1.0 - fu) + m(a0 + 1, b0) * fu;
        let bot = m(a0, b0 + 1) * (1.0 - fu) + m(a0 + 1, b0 + 1) * fu;
        top * (1.0 - fv) + bot * fv
    }

    /// The surface point and normal at tangent offset (u, v), in units of r.
    fn point(&self, u: f32, v: f32) -> (Vec3, Vec3) {
        let f = &self.frame;
        let b = f.bitangent();
        let h = self.at(u, v) - 1.0;
        // One pixel each way; slopes are dimensionless since both axes are in units of r.
        let e = 1.0 / self.size as f32;
        let du = (self.at(u + e, v) - self.at(u - e, v)) / (2.0 * e);
        let dv = (self.at(u, v + e) - self.at(u, v - e)) / (2.0 * e);
        let p = f.origin + (f.tangent * u + b * v + f.normal * h) * self.radius;
        let n = (f.normal - f.tangent * du - b * dv).normalize_or(f.normal);
        (p, n)
    }
}

/// The side k of the model's maps, checked against the contract this build produces.
pub fn map_size(model: &Model) -> Result<usize, InferError> {
    let r = &model.entry.representation;
    let bad = |message: String| InferError::Representation {
        name: model.entry.name.clone(),
        message,
    };
    if r.get("name").and_then(|n| n.as_str()) != Some("sparse-heightmap") {
        return Err(bad(
            "not a super-resolution model (its representation is not sparse-heightmap); pick one whose name starts with upsample-".into(),
        ));
    }
    match r.get("size").and_then(|k| k.as_u64()) {
        Some(k) if (4..=256).contains(&k) => Ok(k as usize),
        other => Err(bad(format!(
            "representation size {other:?}; expected 4 to 256"
        ))),
    }
}

/// A seed's cell in its tangent plane, in δ: the lattice offsets nearer to the seed than to
/// the projections of its neighbours (clipped to ±`CELL_REACH`), and those projections.
struct Cell {
    cand: Vec<(f32, f32)>,
    nbrs: Vec<(f32, f32)>,
}

/// The cell of the seed at `f.origin` (neighbours facing away ignored), clipped to the convex
/// hull of the neighbours' projections and to a disc of `CELL_DISC` × the mean distance to the
/// 6 nearest: on an open border or the tip of a thin part the cell would otherwise reach out
/// past the surface.
fn cell(
    positions: &[Vec3],
    normals: &[Vec3],
    tree: &KdTree,
    f: &Frame,
    delta: f32,
    step: f32,
) -> Cell {
    let b = f.bitangent();
    let near = tree.knn(f.origin, CELL_NEIGHBOURS + 1);
    let close: Vec<f32> = near
        .iter()
        .skip(1)
        .take(6)
        .map(|(_, d2)| d2.sqrt())
        .collect();
    let disc = CELL_DISC * close.iter().sum::<f32>() / close.len().max(1) as f32 / delta;
    let disc2 = if close.is_empty() {
        CELL_REACH * CELL_REACH
    } else {
        disc * disc
    };
    // Points facing away lie on the far side of a thin part: they bound no cell here.
    let nbrs: Vec<(f32, f32)> = near
        .into_iter()
        .filter(|(j, _)| normals[*j as usize].dot(f.normal) > 0.0)
        .map(|(j, _)| (positions[j as usize] - f.origin) / delta)
        .map(|q| (q.dot(f.tangent), q.dot(b)))
        .filter(|(u, v)| u * u + v * v > 1e-12)
        .collect();
    let hull = convex_hull(&nbrs);
    let steps = (CELL_REACH / step).floor() as i32;
    let mut out = Vec::new();
    for j in -steps..=steps {
        for i in -steps..=steps {
            let (u, v) = (i as f32 * step, j as f32 * step);
            let d0 = u * u + v * v;
            if d0 <= disc2
                && inside(&hull, (u, v))
                && nbrs
                    .iter()
                    .all(|(a, c)| (u - a).powi(2) + (v - c).powi(2) > d0)
            {
                out.push((u, v));
            }
        }
    }
    Cell { cand: out, nbrs }
}

/// The convex hull of `pts` and the origin, counter-clockwise (Andrew's monotone chain).
fn convex_hull(pts: &[(f32, f32)]) -> Vec<(f32, f32)> {
    let mut p: Vec<(f32, f32)> = pts.to_vec();
    p.push((0.0, 0.0));
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f32, f32), a: (f32, f32), b: (f32, f32)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut h: Vec<(f32, f32)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let pts: Box<dyn Iterator<Item = &(f32, f32)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in pts {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// True when `q` lies inside (or on) the counter-clockwise polygon `hull`; a hull of under
/// three points (all neighbours on one line) takes everything.
fn inside(hull: &[(f32, f32)], q: (f32, f32)) -> bool {
    if hull.len() < 3 {
        return true;
    }
    (0..hull.len()).all(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        (b.0 - a.0) * (q.1 - a.1) - (b.1 - a.1) * (q.0 - a.0) >= -1e-6
    })
}

/// Picks `m` offsets of the cell by farthest-point selection away from the seed (the origin)
/// and from the mirror images across the cell's borders (twice the distance to a border), so
/// that the neighbours' points on the far side keep their distance too. Ties go to the lowest
/// index, so the choice is deterministic.
fn spread(c: &Cell, m: usize) -> Vec<(f32, f32)> {
    let cand = &c.cand;
    let mut dist: Vec<f32> = cand
        .iter()
        .map(|&(u, v)| {
            let d0 = u * u + v * v;
            c.nbrs.iter().fold(d0, |d, &(a, b)| {
                let q = (a * a + b * b).sqrt();
                let border = ((u - a).powi(2) + (v - b).powi(2) - d0) / (2.0 * q);
                d.min(4.0 * border * border)
            })
        })
        .collect();
    let mut out = Vec::with_capacity(m);
    for _ in 0..m.min(cand.len()) {
        let (best, _) =
            dist.iter().enumerate().fold(
                (0, -1.0f32),
                |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc },
            );
        let (bu, bv) = cand[best];
        out.push((bu, bv));
        for (d, (u, v)) in dist.iter_mut().zip(cand) {
            *d = d.min((u - bu).powi(2) + (v - bv).powi(2));
        }
    }
    out
}

/// Lattice step of the cells for a factor, in δ: enough candidates for the share of each cell.
fn cell_step(factor: usize) -> f32 {
    1.0 / (3.0 * (factor as f32).sqrt()).ceil().max(8.0)
}

/// The new points of a cloud batch by batch ([`BATCH`] seeds each, in seed order), so that a
/// caller can write them out without holding them all: every point's dense map from the
/// model, read off by the mode's grid or, with a factor, inside the point's cell.
pub struct Batches<'a> {
    seeds: Seeds<'a>,
    progress: &'a Progress,
    /// The sparse maps of one batch, reused.
    input: Vec<f32>,
    next: usize,
    /// The seeds to run (indices into the cloud), when not all of them.
    only: Option<&'a [u32]>,
}

/// What every batch reads: the cloud, the settings and the model.
struct Seeds<'a> {
    positions: &'a [Vec3],
    normals: &'a [Vec3],
    tree: &'a KdTree,
    delta: f32,
    params: Params,
    model: &'a Model,
    size: usize,
    /// Each point's index in the whole cloud, when this cloud is a tile of it: what seeds the
    /// random choices and numbers the new points' seeds.
    ids: Option<&'a [u32]>,
}

impl<'a> Batches<'a> {
    /// The batches of the cloud `positions` (with oriented `normals`, k-d `tree`, spacing
    /// `delta`); fails when `model` is not a super-resolution model.
    pub fn new(
        positions: &'a [Vec3],
        normals: &'a [Vec3],
        tree: &'a KdTree,
        delta: f32,
        params: &Params,
        model: &'a Model,
        progress: &'a Progress,
    ) -> Result<Self, InferError> {
        let size = map_size(model)?;
        Ok(Self {
            seeds: Seeds {
                positions,
                normals,
                tree,
                delta,
                params: *params,
                model,
                size,
                ids: None,
            },
            progress,
            input: vec![0f32; BATCH.min(positions.len().max(1)) * size * size],
            next: 0,
            only: None,
        })
    }

    /// Runs only the seeds `seeds` (ascending indices into the cloud), for a tile whose other
    /// points are its halo; `ids` gives every point's index in the whole cloud, so that each
    /// seed makes the points it would make in the whole cloud.
    pub fn tile(mut self, seeds: &'a [u32], ids: &'a [u32]) -> Self {
        self.only = Some(seeds);
        self.seeds.ids = Some(ids);
        self
    }
}

impl Seeds<'_> {
    fn frame(&self, i: usize) -> Frame {
        Frame::new(self.positions[i], self.normals[i], 0.0)
    }

    /// Per-seed offsets in δ: the mode's grid, or factor − 1 points in the seed's cell. The
    /// input is area-uniform on average, so each seed stands for the same area; per-seed
    /// estimates (a k-th neighbour distance, the cell's area) were measured to bias the count
    /// on thin parts, whose cells are clipped small (docs/results.md).
    fn offsets(&self, i: usize) -> Vec<(f32, f32)> {
        match self.params.factor {
            Some(factor) => {
                let want = factor - 1;
                let (pos, nrm, tree, delta) = (self.positions, self.normals, self.tree, self.delta);
                // A cell too small for its points is sampled more finely.
                let mut step = cell_step(factor);
                let mut cl = cell(pos, nrm, tree, &self.frame(i), delta, step);
                for _ in 0..4 {
                    if cl.cand.len() >= want {
                        break;
                    }
                    step *= 0.5;
                    cl = cell(pos, nrm, tree, &self.frame(i), delta, step);
                }
                let mut picked = spread(&cl, want);
                // Only a cell with no room at all (every neighbour on the seed) is left short:
                // its points go on the seed, so the count holds.
                picked.resize(want, (0.0, 0.0));
                picked
            }
            None => {
                let (m, h) = self.params.mode.grid();
                let c = (m as f32 - 1.0) * 0.5;
                (0..m * m)
                    .map(|j| (((j % m) as f32 - c) * h, ((j / m) as f32 - c) * h))
                    .collect()
            }
        }
    }

    /// The index in the whole cloud of point `i`.
    fn id(&self, i: usize) -> usize {
        self.ids.map_or(i, |g| g[i] as usize)
    }

    /// The new points of the seeds `which` (indices into the cloud), their sparse maps built
    /// in `input`.
    fn batch(&self, input: &mut [f32], which: &[u32]) -> Result<Upsampled, InferError> {
        let b = which.len();
        let k = self.size;
        let radius = self.params.mode.radius() * self.delta;
        let hp = HeightmapParams {
            size: k,
            radius,
            max_neighbours: MAX_NEIGHBOURS_SPARSE,
            seed: 0,
        };
        // Every run gets the buffer's full batch (a short one padded with empty maps): ONNX
        // Runtime keeps memory for each batch shape it meets, and the short last batches of
        // many tiles made its peak step up (docs/results.md).
        let full = input.len() / (k * k);
        input[b * k * k..].fill(0.0);
        let maps = &mut input[..b * k * k];
        maps.par_chunks_mut(k * k)
            .enumerate()
            .for_each_init(Scratch::default, |s, (j, row)| {
                let i = which[j] as usize;
                let (pos, nrm) = (self.positions, Some(self.normals));
                // The index only seeds the choice among many neighbours.
                let (tree, f, id) = (self.tree, &self.frame(i), self.id(i));
                heightmap::sparse_into(pos, nrm, tree, id, f, &hp, s, row);
            });
        let dense = self.model.run(&[full, 1, k, k], input)?;
        if dense.len() < b * k * k {
            return Err(InferError::Run {
                name: self.model.entry.name.clone(),
                message: format!("returned {} values for {b} maps of {k}×{k}", dense.len()),
            });
        }
        let pts: Vec<Vec<(Vec3, Vec3)>> = (0..b)
            .into_par_iter()
            .map(|j| {
                let i = which[j] as usize;
                let map = DenseMap {
                    frame: self.frame(i),
                    radius,
                    size: k,
                    values: &dense[j * k * k..(j + 1) * k * k],
                };
                let scale = self.delta / radius;
                self.offsets(i)
                    .into_iter()
                    .map(|(u, v)| map.point(u * scale, v * scale))
                    .collect()
            })
            .collect();
        let mut out = Upsampled::default();
        for (j, ps) in pts.into_iter().enumerate() {
            for (q, nq) in ps {
                out.positions.push(q);
                out.normals.push(nq);
                out.seeds.push(self.id(which[j] as usize) as u32);
            }
        }
        Ok(out)
    }
}

impl Iterator for Batches<'_> {
    type Item = Result<Upsampled, InferError>;

    /// The next batch; `None` after the last one or once the run is cancelled.
    fn next(&mut self) -> Option<Self::Item> {
        let n = self.only.map_or(self.seeds.positions.len(), |o| o.len());
        if self.next >= n || self.progress.is_cancelled() {
            return None;
        }
        let (start, b) = (self.next, BATCH.min(n - self.next));
        self.next += b;
        let all: Vec<u32>;
        let which = match self.only {
            Some(o) => &o[start..start + b],
            None => {
                all = (start as u32..(start + b) as u32).collect();
                &all
            }
        };
        let out = self.seeds.batch(&mut self.input, which);
        self.progress
            .report("upsample", (start + b) as f32 / n as f32);
        Some(out)
    }
}

/// New points for the cloud `positions` (with oriented `normals`, k-d `tree`, spacing
/// `delta`), all [`Batches`] gathered.
pub fn upsample(
    positions: &[Vec3],
    normals: &[Vec3],
    tree: &KdTree,
    delta: f32,
    p: &Params,
    model: &Model,
    progress: &Progress,
) -> Result<Upsampled, InferError> {
    let mut out = Upsampled::default();
    for b in Batches::new(positions, normals, tree, delta, p, model, progress)? {
        let b = b?;
        out.positions.extend(b.positions);
        out.normals.extend(b.normals);
        out.seeds.extend(b.seeds);
    }
    Ok(out)
}

/// Field values at `queries` from the nearest points of the cloud (inverse squared distance
/// over the 4 nearest).
pub fn interpolate(tree: &KdTree, field: &[f32], queries: &[Vec3]) -> Vec<f32> {
    queries
        .par_iter()
        .map(|q| {
            let (mut num, mut den) = (0f32, 0f32);
            for (j, d2) in tree.knn(*q, 4) {
                let w = 1.0 / (d2 + 1e-12);
                num += w * field[j as usize];
                den += w;
            }
            if den > 0.0 {
                num / den
            } else {
                0.0
            }
        })
        .collect()
}

/// Margin of the refinement band beyond the field's own reach, in δ of the input.
pub const BAND_MARGIN: f32 = 2.0;
/// Carried field below which a point is left out of the band (where the network puts no edge
/// near; the gate `crease_distance::refine` had before it read every point).
pub const BAND_GATE: f32 = 0.3;
/// Nearest points searched for a fitted crease by a band point without its own.
const CREASE_NEIGHBOURS: usize = 16;

/// Points whose carried field `s` (max(0, 1 − d/(4·`from`)) in the input's spacing `from`) is
/// at least [`BAND_GATE`] and puts an edge within 4·`to` + [`BAND_MARGIN`]·`from`: where the
/// field in the new spacing `to` can be non-zero, with a margin for the input field's own
/// error.
pub fn band(s: &[f32], from: f32, to: f32) -> Vec<u32> {
    let reach = 4.0 * to + BAND_MARGIN * from;
    (0..s.len() as u32)
        .filter(|&i| {
            let v = s[i as usize];
            v >= BAND_GATE && 4.0 * from * (1.0 - v) < reach
        })
        .collect()
}

/// The field on the upsampled cloud `c` (max(0, 1 − d/4δ) in its own δ) from the field
/// `carried` to it from the input (spacing `from`). In the [`band`], a point's distance to the
/// crease of its two faces ([`crease_distance`]), or to that of its nearest point with one;
/// where no crease fits near, the carried field re-expressed in the new δ (its error grows by
/// the spacings' ratio); 0 outside the band. No network runs on the new cloud.
pub fn refine_field(c: &Cloud, carried: &[f32], from: f32, progress: &Progress) -> Vec<f32> {
    let band = band(carried, from, c.delta);
    // No fillet test: the network gated these points already, and the upsampled edges are
    // rounded, so the test rejected a third of real edges (docs/results.md).
    let fits = crease_distance::creases_at(c, &band, false, progress);
    let mut crease = vec![None; c.positions.len()];
    for (&i, f) in band.iter().zip(fits) {
        crease[i as usize] = f;
    }
    let four = 4.0 * spatial::tangential_delta(c.positions, c.normals, c.tree);
    let ratio = from / c.delta;
    let values: Vec<f32> = band
        .par_iter()
        .map(|&i| {
            let q = c.positions[i as usize];
            let d = crease[i as usize].map(|cr| cr.distance).or_else(|| {
                c.tree
                    .knn(q, CREASE_NEIGHBOURS)
                    .into_iter()
                    .find_map(|(j, _)| crease[j as usize])
                    .map(|cr| cr.line_distance(q))
            });
            match d {
                Some(d) => (1.0 - d / four).max(0.0),
                None => (1.0 - ratio * (1.0 - carried[i as usize])).max(0.0),
            }
        })
        .collect();
    let mut s = vec![0f32; c.positions.len()];
    for (&i, v) in band.iter().zip(values) {
        s[i as usize] = v;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_on_a_square_lattice_is_the_square_around_the_point() {
        let pos: Vec<Vec3> = (0..49)
            .map(|i| Vec3::new((i % 7) as f32, (i / 7) as f32, 0.0))
            .collect();
        let tree = KdTree::new(&pos);
        let f = Frame::new(pos[24], Vec3::Z, 0.0);
        let c = cell(&pos, &vec![Vec3::Z; 49], &tree, &f, 1.0, 0.05);
        // Strictly nearer: the square (-0.5, 0.5)² of 19×19 lattice offsets, inside the disc
        // (0.6 × the mean distance 1.14 to the 6 nearest).
        assert_eq!(c.cand.len(), 19 * 19);
        assert!(c.cand.iter().all(|(u, v)| u.abs() < 0.5 && v.abs() < 0.5));
        // Three points and the seed stay apart and off the borders, where the neighbours'
        // points would come close.
        let picked = spread(&c, 3);
        assert_eq!(picked.len(), 3);
        let mut all = picked.clone();
        all.push((0.0, 0.0));
        for (i, p) in all.iter().enumerate() {
            assert!(p.0.abs() < 0.45 && p.1.abs() < 0.45, "{picked:?}");
            for q in &all[i + 1..] {
                let d = ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt();
                assert!(d > 0.35, "{picked:?}");
            }
        }
    }

    /// The shipped model's new points for `pos` (PCA normals, k = 30).
    fn run(pos: &[Vec3], p: Params) -> (Upsampled, f32) {
        let tree = KdTree::new(pos);
        let nrm = crate::core::normals::compute(pos, &tree, 30, &Progress::hidden());
        let d = crate::core::spatial::delta(pos, &tree);
        let m = crate::features::infer::cached(DEFAULT_MODEL).unwrap();
        (
            upsample(pos, &nrm, &tree, d, &p, &m, &Progress::hidden()).unwrap(),
            d,
        )
    }

    /// The largest height error (in δ) and the smallest |n_z| of the new points of the plane
    /// z = 0.3 in `pos`, away from its open border (one radius).
    fn plane_errors(pos: &[Vec3], p: Params) -> (f32, f32) {
        let (up, d) = run(pos, p);
        let inner = 1.0 - 5.0 * d;
        let inside = |q: &Vec3| q.x.abs() < inner && q.y.abs() < inner;
        let worst = up
            .positions
            .iter()
            .filter(|q| inside(q))
            .map(|q| (q.z - 0.3).abs() / d)
            .fold(0f32, f32::max);
        let tilt = up
            .positions
            .iter()
            .zip(&up.normals)
            .filter(|(q, _)| inside(q))
            .map(|(_, n)| n.z.abs())
            .fold(1f32, f32::min);
        (worst, tilt)
    }

    const SMOOTH: Params = Params {
        mode: Mode::Smooth,
        factor: None,
    };
    const FACTOR_4: Params = Params {
        mode: Mode::Smooth,
        factor: Some(4),
    };

    #[test]
    fn a_plane_upsampled_stays_a_plane() {
        // Issue #13's bound, 0.05δ, on a Poisson-disk sample (as scanners' patterns and the
        // benchmarks' inputs are): measured 0.006δ in both modes with the model of 918bba1.
        let square = crate::core::mesh::TriMesh {
            vertices: vec![
                Vec3::new(-1.0, -1.0, 0.3),
                Vec3::new(1.0, -1.0, 0.3),
                Vec3::new(1.0, 1.0, 0.3),
                Vec3::new(-1.0, 1.0, 0.3),
            ],
            faces: vec![[0, 1, 2], [0, 2, 3]],
        };
        let pos = crate::core::sampling::sample_poisson(&square, 3000, 3).positions;
        for p in [SMOOTH, FACTOR_4] {
            let (worst, tilt) = plane_errors(&pos, p);
            assert!(worst <= 0.05, "{p:?}: {worst} δ off the plane");
            assert!(tilt > 0.99, "{p:?}: a normal {tilt} off the plane's");
        }
    }

    #[test]
    fn a_clumpy_plane_upsampled_stays_near_the_plane() {
        let mut rng = crate::core::seed::run_rng(5);
        use rand::Rng;
        let pos: Vec<Vec3> = (0..3000)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    0.3,
                )
            })
            .collect();
        // A uniform random sample has voids: the maps' heights there are off by up to 0.080δ
        // in smooth mode, and 0.181δ with a factor of 4, whose points reach 1–1.4δ into the
        // voids (mean 0.005δ within 0.75δ of the seed, 0.048δ at 1.25–1.5δ). The bounds pin
        // that; issue #13's 0.05δ holds on Poisson-disk input (the test above).
        for (p, bound) in [(SMOOTH, 0.1), (FACTOR_4, 0.25)] {
            let (worst, tilt) = plane_errors(&pos, p);
            assert!(worst <= bound, "{p:?}: {worst} δ off the plane");
            // The factor mode reads points farther out, where the map's slope is off by up to 21°.
            let floor = if p.factor.is_some() { 0.9 } else { 0.95 };
            assert!(tilt > floor, "{p:?}: a normal {tilt} off the plane's");
        }
    }

    #[test]
    fn a_factor_gives_the_exact_count_and_new_points_on_a_sphere_with_outward_normals() {
        let mesh = crate::core::shapes::icosphere(1.0, 6);
        let pos = crate::core::sampling::sample_poisson(&mesh, 2000, 3).positions;
        let (up, d) = run(
            &pos,
            Params {
                mode: Mode::Smooth,
                factor: Some(4),
            },
        );
        assert_eq!(pos.len() + up.positions.len(), 4 * pos.len());
        // Radial error of the new points against that of chords at the same spacing.
        let err: Vec<f32> = up
            .positions
            .iter()
            .map(|q| (q.length() - 1.0).abs())
            .collect();
        let mean = err.iter().sum::<f32>() / err.len() as f32;
        let chord = (d * 0.5).powi(2) / 2.0;
        assert!(
            mean < chord,
            "mean radial error {mean} vs a half-spacing chord's {chord}"
        );
        let outward = up
            .positions
            .iter()
            .zip(&up.normals)
            .filter(|(q, n)| q.dot(**n) > 0.9)
            .count();
        assert!(
            outward as f32 > 0.99 * up.positions.len() as f32,
            "{outward}"
        );
        // Each seed's points stay in its cell: none nearer to another input point... mostly.
        let tree = KdTree::new(&pos);
        let own = up
            .positions
            .iter()
            .zip(&up.seeds)
            .filter(|(q, s)| tree.knn(**q, 1)[0].0 == **s)
            .count();
        assert!(own as f32 > 0.9 * up.positions.len() as f32, "{own}");
    }

    #[test]
    fn the_hull_bounds_a_border_seed_s_cell() {
        let hull = convex_hull(&[(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.5, 0.5), (0.0, 0.2)]);
        // The origin is on the border of its neighbours' hull: nothing below it is inside.
        assert_eq!(hull, vec![(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]);
        assert!(inside(&hull, (0.1, 0.3)) && !inside(&hull, (0.0, -0.1)));
        assert!(inside(&convex_hull(&[(1.0, 1.0)]), (5.0, 5.0)));
    }

    #[test]
    fn the_band_holds_the_points_the_field_puts_within_reach() {
        // Input spacing 2, new spacing 1: reach 4 + 4 = 8, so s > 1 − 8/8 = 0.
        // (and s ≥ 0.3, the gate).
        assert_eq!(band(&[0.0, 0.01, 0.5, 1.0], 2.0, 1.0), vec![2, 3]);
        // New spacing 0.25 (8 times finer): reach 1 + 4 = 5 of 8, so s > 0.375.
        assert_eq!(band(&[0.3, 0.375, 0.4, 0.9], 2.0, 0.25), vec![2, 3]);
    }

    #[test]
    fn mode_grids_give_the_thesis_factors() {
        assert_eq!(Mode::Smooth.per_point(), 16);
        assert_eq!(Mode::Even.per_point(), 16);
        assert_eq!(Mode::Superdense.per_point(), 256);
        // Smooth covers one δ square: 4 points 0.25δ apart.
        assert_eq!(Mode::Smooth.grid(), (4, 0.25));
        assert_eq!(Mode::Even.grid(), (4, 0.5));
    }
}
