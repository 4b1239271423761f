//! Feature-aware smoothing (thesis §3.3): the anisotropic Gaussian kernel of §3.3.2
//! (Algorithm 3) shaped by the sharpness field, the barrier-plane variants of §3.3.1, and
//! edge placement (clones of near-edge points climbing the sharpness field to its ridge; the
//! sheets method places its own in `edge_points`).

use glam::{Vec2, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::core::kernel::exp_neg;
use crate::core::mls::{Scratch, Surface};
use crate::core::normals;
use crate::core::progress::Progress;
use crate::core::spatial::{self, KdTree};
use crate::features::edge_points;
use crate::features::edges::{Barrier, EdgeGraph};
use crate::features::field::Field;
use crate::features::refit;
use crate::features::sheets::{self, SheetScratch};
use crate::features::sphere_fit;
use crate::features::stragglers;
use crate::local::grid::{self, GridParams, RadialGrid};

/// Default smoothing radius R, in δ.
pub const DEFAULT_RADIUS: f32 = 8.0;
/// Sharpness a spoke's local maximum must exceed to be a barrier (s_min).
pub const S_MIN: f32 = 0.3;
/// Rise above the lowest sharpness seen so far on a spoke that makes a maximum a crossing;
/// keeps noise along a ridge from cutting spokes that run along it.
const RISE: f32 = 0.1;
/// Default smoothing passes of the barrier methods: the second pass runs on the first's
/// output (docs/results.md).
pub const DEFAULT_ITERATIONS: usize = 2;
/// Default smoothing passes of `sheets` before its refits. A first pass before them moves
/// nothing and only takes each point's normal from its sheets: on the val split, that pass and
/// two more gave lower near-edge D2M than three from the PCA normals (docs/results.md).
pub const SHEETS_ITERATIONS: usize = 2;
/// Rings and spokes of the smoothing kernel's radial grid: spacing R/15 ≈ 0.5δ at R = 8δ.
/// The proxy surface (r = 3δ) interpolates sharpness smoothly at that scale; 15×15 grids gave
/// the same D2M as 30×30 within 2% (docs/results.md) at a third of the time.
pub const KERNEL_GRID: usize = 15;
/// Refits of a point's kernel from where its last step landed (MLS-style projection).
const RECENTER_STEPS: usize = 2;
/// Steps shorter than this (in δ) end the refits.
const RECENTER_MIN: f32 = 0.5;
/// Points at least this sharp are cloned and moved onto the ridge.
const CLONE_MIN: f32 = 0.5;
/// Farthest a clone may travel in its tangent plane, in δ.
const CLONE_TRAVEL: f32 = 4.0;

/// Sheets meeting at more than 30° (this cosine) make a crease.
const CREASE_COS: f32 = 0.866;

/// How neighbours across sharp edges are excluded from the weighted average.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Anisotropic Gaussian on a radial grid, cut at sharpness ridges (§3.3.2, the thesis's
    /// Algorithm 3).
    Kernel,
    /// One barrier plane fitted to the sharp neighbours (§3.3.1.1).
    LocalPlanes,
    /// Barrier planes of the edge graph; a neighbour must be on the point's side of all (§3.3.1.2).
    GraphAnd,
    /// Barrier planes of the two nearest graph edges, each at its nearest vertex (§3.3.1.2).
    GraphNearest2,
    /// No barriers: one surface per mode of the neighbours' normals, and the point moves onto
    /// the nearest (`sheets`); edge points go where two of them meet. Reads no sharpness.
    /// The default: nearer the surface and faster than the kernel (docs/results.md, #14).
    #[default]
    Sheets,
}

impl Method {
    /// True when the method needs an edge graph.
    pub fn needs_graph(self) -> bool {
        matches!(self, Method::GraphAnd | Method::GraphNearest2)
    }

    /// True when the method reads the sharpness field.
    pub fn needs_sharpness(self) -> bool {
        self != Method::Sheets
    }

    /// Smoothing passes when none are asked for: `sheets` moves each point onto a fitted
    /// surface, so later passes only refine (3, then its refits and one closing pass, measured
    /// best); the kernel's second pass already runs on the first's output (docs/results.md).
    pub fn default_iterations(self) -> usize {
        match self {
            Method::Sheets => SHEETS_ITERATIONS,
            _ => DEFAULT_ITERATIONS,
        }
    }
}

/// What surface is fitted to a point's weighted neighbours before it is moved onto it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Fit {
    /// The weighted mean plane (a step along the mean normal, §3.3.2).
    Plane,
    /// An algebraic sphere fitted to points and normals (Guennebaud & Gross 2007); no
    /// shrinkage on curved faces. With `sheets`: a quadric height field (a jet of degree 2).
    #[default]
    Sphere,
}

/// Smoothing settings; radii in δ.
#[derive(Debug, Clone, Copy)]
pub struct Params {
    /// Smoothing radius R in δ.
    pub radius: f32,
    /// Barrier sharpness s_min.
    pub s_min: f32,
    /// Smoothing passes.
    pub iterations: usize,
    /// Neighbour-exclusion method.
    pub method: Method,
    /// Also place clones of near-edge points on the edges.
    pub place_edges: bool,
    /// Surface fitted to the weighted neighbours.
    pub fit: Fit,
    /// Rings and spokes of the kernel grid.
    pub grid: usize,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            radius: DEFAULT_RADIUS,
            s_min: S_MIN,
            iterations: SHEETS_ITERATIONS,
            method: Method::Sheets,
            place_edges: true,
            fit: Fit::Sphere,
            grid: KERNEL_GRID,
        }
    }
}

/// Per-thread buffers for computing one point's neighbour weights.
#[derive(Default)]
pub struct KernelScratch {
    mls: Scratch,
    grid: RadialGrid,
    gw: Vec<f32>,
    uv: Vec<Vec2>,
    rho: Vec<f32>,
    near: Vec<u32>,
    chains: Vec<(u32, u32, f32)>,
    /// Neighbours of the last point, within R.
    pub nbrs: Vec<u32>,
    /// True when a barrier cut the last point's kernel.
    pub cut: bool,
    /// Their weights, parallel to `nbrs`.
    pub weights: Vec<f32>,
    /// Where the kernel sits when not at the point: its position and normal.
    pub at: Option<(Vec3, Vec3)>,
}

impl KernelScratch {
    /// Buffers sized for spoke walking.
    pub fn new() -> Self {
        Self {
            mls: grid::spoke_scratch(),
            ..Default::default()
        }
    }

    /// Position and normal the kernel sits at: `at`, else point `i`'s own.
    fn origin(&self, f: &Field, i: usize) -> (Vec3, Vec3) {
        self.at.unwrap_or((f.positions[i], f.normals[i]))
    }
}

/// Grid-point weights of Algorithm 3: along each spoke a Gaussian of the geodesic distance
/// with σ = ⅓ of the distance to the barrier point (the one before the first sharpness
/// maximum above `s_min`), and zero at and beyond the maximum. `out[i * spokes + j]`.
pub fn grid_weights(g: &RadialGrid, s_min: f32, out: &mut Vec<f32>) -> bool {
    let mut any_cut = false;
    let (ni, nj) = (g.rings, g.spokes);
    out.clear();
    out.resize(ni * nj, 0.0);
    for j in 0..nj {
        let s = |i: usize| g.values[i * nj + j];
        let mut lo = g.center_value;
        let mut peak = None;
        for i in 0..ni {
            lo = lo.min(s(i));
            if s(i) > s_min && s(i) - lo >= RISE {
                let mut m = i;
                while m + 1 < ni && s(m + 1) >= s(m) {
                    m += 1;
                }
                peak = Some(m);
                break;
            }
        }
        let mut d = 0.0;
        let mut prev = g.center;
        for i in 0..ni {
            let p = g.points[i * nj + j];
            d += p.distance(prev);
            prev = p;
            out[i * nj + j] = d;
        }
        any_cut |= peak.is_some();
        let (cut, barrier) = match peak {
            Some(0) => (0, None),
            Some(m) => (m, Some(m - 1)),
            None => (ni, Some(ni - 1)),
        };
        let sigma = barrier.map_or(0.0, |b| out[b * nj + j] / 3.0);
        for i in 0..ni {
            let k = i * nj + j;
            out[k] = if i >= cut || sigma <= 0.0 {
                0.0
            } else {
                let d = out[k];
                exp_neg(-d * d / (2.0 * sigma * sigma))
            };
        }
    }
    if g.center_value >= s_min {
        any_cut |= one_sided(g, out);
    }
    any_cut
}

/// A point on a ridge sees no sharpness rise on any spoke, so nothing cuts its kernel and it
/// would be averaged across the edge. Keep the half of the grid that faces the least sharp
/// direction (one face of the edge) and drop the rest; true when anything was dropped.
fn one_sided(g: &RadialGrid, out: &mut [f32]) -> bool {
    let (ni, nj) = (g.rings, g.spokes);
    let near = (ni / 4).max(1);
    let mean = |j: usize| (0..near).map(|i| g.values[i * nj + j]).sum::<f32>();
    let Some(low) = (0..nj).min_by(|a, b| mean(*a).total_cmp(&mean(*b))) else {
        return false;
    };
    let mut dropped = false;
    for j in 0..nj {
        let turn = std::f32::consts::TAU * (j as f32 - low as f32) / nj as f32;
        if turn.cos() <= 0.0 {
            for i in 0..ni {
                dropped |= out[i * nj + j] > 0.0;
                out[i * nj + j] = 0.0;
            }
        }
    }
    dropped
}

/// Barycentric coordinates of `q` in the 2D triangle `abc`.
fn barycentric(q: Vec2, a: Vec2, b: Vec2, c: Vec2) -> Option<[f32; 3]> {
    let (e0, e1, v) = (b - a, c - a, q - a);
    let det = e0.perp_dot(e1);
    if det.abs() <= 1e-30 {
        return None;
    }
    let l1 = v.perp_dot(e1) / det;
    let l2 = e0.perp_dot(v) / det;
    Some([1.0 - l1 - l2, l1, l2])
}

/// Tangent-plane coordinates of every grid vertex (`uv[0]` is the centre) and their radii
/// (`rho`, without the centre), so neighbours are located by where they lie along the surface,
/// whatever their noise offset.
fn planar_grid(g: &RadialGrid, uv: &mut Vec<Vec2>, rho: &mut Vec<f32>) {
    let t2 = g.normal.cross(g.tangent);
    uv.clear();
    uv.push(Vec2::ZERO);
    uv.extend(g.points.iter().map(|p| {
        let v = *p - g.center;
        Vec2::new(v.dot(g.tangent), v.dot(t2))
    }));
    rho.clear();
    rho.extend(uv[1..].iter().map(|v| v.length()));
}

/// Weight of neighbour `q` interpolated on the triangulated grid: its triangle is found from
/// its polar coordinates (angle → spoke pair, radius → rings) and it is interpolated in the
/// tangent plane, so its height above the grid does not matter; zero when it lies beyond the
/// grid or when any corner of its triangle has zero weight (beyond a barrier).
fn locate_weight(g: &RadialGrid, gw: &[f32], uv: &[Vec2], rho: &[f32], q: Vec3) -> f32 {
    let (ni, nj) = (g.rings, g.spokes);
    let t2 = g.normal.cross(g.tangent);
    let v = q - g.center;
    let pq = Vec2::new(v.dot(g.tangent), v.dot(t2));
    let r = pq.length();
    let theta = pq.y.atan2(pq.x).rem_euclid(std::f32::consts::TAU);
    let u = theta / (std::f32::consts::TAU / nj as f32) - 0.5;
    let j0 = (u.floor() as isize).rem_euclid(nj as isize) as usize;
    let j1 = (j0 + 1) % nj;
    // uv[0] is the centre; grid vertex (i, j) is uv[1 + i·nj + j].
    let at = |i: usize, j: usize| i * nj + j;
    let ring = |j: usize| (0..ni).position(|i| rho[at(i, j)] > r).unwrap_or(ni);
    let (a, b) = (ring(j0), ring(j1));
    let lo = a.min(b).saturating_sub(1);
    let hi = (a.max(b) + 1).min(ni);
    let weigh = |l: [f32; 3], ws: [f32; 3]| {
        if ws.iter().any(|&w| w <= 0.0) {
            0.0
        } else {
            (l[0] * ws[0] + l[1] * ws[1] + l[2] * ws[2]).max(0.0)
        }
    };
    let inside = |l: &[f32; 3]| l.iter().all(|&x| x >= -1e-3);
    if lo == 0 {
        let (p0, p1) = (at(0, j0), at(0, j1));
        if let Some(l) = barycentric(pq, uv[0], uv[1 + p0], uv[1 + p1]).filter(inside) {
            return weigh(l, [1.0, gw[p0], gw[p1]]);
        }
    }
    for i in lo..hi.min(ni - 1) {
        let (p00, p10, p11, p01) = (at(i, j0), at(i + 1, j0), at(i + 1, j1), at(i, j1));
        for (x, y, z) in [(p00, p10, p11), (p00, p11, p01)] {
            if let Some(l) = barycentric(pq, uv[1 + x], uv[1 + y], uv[1 + z]).filter(inside) {
                return weigh(l, [gw[x], gw[y], gw[z]]);
            }
        }
    }
    0.0
}

/// Anisotropic-kernel weights (§3.3.2) of point `i`'s neighbours within `grid.radius`,
/// left in `k.nbrs` and `k.weights`.
pub fn kernel_weights(
    f: &Field,
    surface: &Surface,
    i: usize,
    grid: &GridParams,
    s_min: f32,
    k: &mut KernelScratch,
) {
    let (p, n) = k.origin(f, i);
    grid::unfold_into(surface, p, n, grid, &mut k.mls, &mut k.grid);
    k.cut = grid_weights(&k.grid, s_min, &mut k.gw);
    let g = &k.grid;
    planar_grid(g, &mut k.uv, &mut k.rho);
    f.tree.within_into(p, grid.radius, &mut k.nbrs);
    k.nbrs.sort_unstable();
    k.weights.clear();
    for &j in &k.nbrs {
        // w₀₀ = 1: the point itself always counts.
        let w = if j as usize == i {
            1.0
        } else {
            locate_weight(g, &k.gw, &k.uv, &k.rho, f.positions[j as usize])
        };
        k.weights.push(w);
    }
}

/// Isotropic Gaussian weights (σ = R/3) of point `i`'s neighbours within `radius`, by
/// distance in the point's tangent plane.
fn gaussian_weights(f: &Field, i: usize, radius: f32, k: &mut KernelScratch) {
    let (p, n) = k.origin(f, i);
    k.cut = false;
    f.tree.within_into(p, radius, &mut k.nbrs);
    k.nbrs.sort_unstable();
    let c = -4.5 / (radius * radius);
    // A 3D distance would favour neighbours displaced to the point's own side by noise and
    // keep a third of a 2δ offset; the tangent-plane distance does not see the offset.
    k.weights.clear();
    k.weights.extend(k.nbrs.iter().map(|&j| {
        let q = f.positions[j as usize] - p;
        let h = q.dot(n);
        exp_neg(c * (q.length_squared() - h * h))
    }));
}

/// Local barrier plane (§3.3.1.1): through the centroid of the sharp neighbours, containing
/// their best-fit line and their mean normal; neighbours on the far side get zero weight.
fn local_plane_weights(f: &Field, i: usize, radius: f32, s_min: f32, k: &mut KernelScratch) {
    gaussian_weights(f, i, radius, k);
    let sharp = || {
        k.nbrs
            .iter()
            .map(|&j| j as usize)
            .filter(|&j| f.sharpness[j] > s_min)
    };
    let count = sharp().count();
    if count < 3 {
        return;
    }
    let (c, cov, _) = normals::covariance(sharp().map(|j| f.positions[j]));
    let ne = sharp().map(|j| f.normals[j]).sum::<Vec3>();
    let (_, vecs) = normals::sym_eigen(cov);
    let m = vecs[2].cross(ne).normalize_or_zero();
    if m == Vec3::ZERO {
        return;
    }
    let side = (f.positions[i] - c).dot(m);
    for (w, &j) in k.weights.iter_mut().zip(&k.nbrs) {
        if (f.positions[j as usize] - c).dot(m) * side < 0.0 {
            *w = 0.0;
            k.cut = true;
        }
    }
}

/// Barrier planes of an edge graph, with a tree over their points.
pub struct Barriers {
    planes: Vec<Barrier>,
    tree: KdTree,
}

impl Barriers {
    /// The barrier planes of `graph`.
    pub fn new(graph: &EdgeGraph) -> Self {
        let planes = graph.barriers();
        let pts: Vec<Vec3> = planes.iter().map(|b| b.point).collect();
        Self {
            tree: KdTree::new(&pts),
            planes,
        }
    }
}

/// Edge-graph barrier weights (§3.3.1.2) under the AND rule or the nearest-two-edges rule.
fn graph_weights(
    f: &Field,
    i: usize,
    radius: f32,
    b: &Barriers,
    nearest2: bool,
    k: &mut KernelScratch,
) {
    gaussian_weights(f, i, radius, k);
    if b.planes.is_empty() {
        return;
    }
    let p = f.positions[i];
    b.tree.within_into(p, radius, &mut k.near);
    k.near.sort_unstable();
    let side = |q: Vec3, pl: &Barrier| (q - pl.point).dot(pl.normal);
    if !nearest2 {
        for (w, &j) in k.weights.iter_mut().zip(&k.nbrs) {
            let q = f.positions[j as usize];
            if k.near.iter().any(|&t| {
                let pl = &b.planes[t as usize];
                side(p, pl) * side(q, pl) < 0.0
            }) {
                *w = 0.0;
                k.cut = true;
            }
        }
        return;
    }
    k.chains.clear();
    for &t in &k.near {
        let pl = &b.planes[t as usize];
        let d = pl.point.distance_squared(p);
        match k.chains.iter_mut().find(|c| c.0 == pl.chain) {
            Some(c) if d < c.2 => *c = (pl.chain, t, d),
            Some(_) => {}
            None => k.chains.push((pl.chain, t, d)),
        }
    }
    k.chains
        .sort_unstable_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
    k.chains.truncate(2);
    for &(chain, ti, _) in &k.chains {
        let si = side(p, &b.planes[ti as usize]);
        for (w, &j) in k.weights.iter_mut().zip(&k.nbrs) {
            let q = f.positions[j as usize];
            let nearest = k
                .near
                .iter()
                .map(|&t| &b.planes[t as usize])
                .filter(|pl| pl.chain == chain)
                .min_by(|a, b| {
                    a.point
                        .distance_squared(q)
                        .total_cmp(&b.point.distance_squared(q))
                });
            if let Some(pl) = nearest {
                if side(q, pl) * si < 0.0 {
                    *w = 0.0;
                    k.cut = true;
                }
            }
        }
    }
}

/// Neighbour weights of point `i` under `params` (radius in δ of `f`), left in `k`.
pub fn weights(
    f: &Field,
    surface: &Surface,
    i: usize,
    params: &Params,
    barriers: Option<&Barriers>,
    k: &mut KernelScratch,
) {
    let radius = params.radius * f.delta;
    match (params.method, barriers) {
        (Method::Kernel, _) => {
            let grid = GridParams {
                rings: params.grid,
                spokes: params.grid,
                ..GridParams::new(radius)
            };
            kernel_weights(f, surface, i, &grid, params.s_min, k)
        }
        (Method::LocalPlanes, _) => local_plane_weights(f, i, radius, params.s_min, k),
        (Method::GraphAnd, Some(b)) => graph_weights(f, i, radius, b, false, k),
        (Method::GraphNearest2, Some(b)) => graph_weights(f, i, radius, b, true, k),
        // Sheets fit no weighted average of this kind; graph methods without a graph fall back.
        _ => gaussian_weights(f, i, radius, k),
    }
}

/// Moves the point onto the surface fitted to its weighted neighbours ([`sphere_fit::project`]).
fn displace(f: &Field, i: usize, k: &KernelScratch, fit: Fit, radius: f32) -> (Vec3, Vec3) {
    let (p, n) = k.origin(f, i);
    let items = k
        .nbrs
        .iter()
        .zip(&k.weights)
        .map(|(&j, &w)| (f.positions[j as usize], f.normals[j as usize], w));
    sphere_fit::project(p, n, items, fit == Fit::Sphere, radius)
}

/// Result of smoothing: the input points moved, and the points placed on edges.
#[derive(Debug, Clone, Default)]
pub struct Smoothed {
    /// Smoothed positions, in input order.
    pub positions: Vec<Vec3>,
    /// Their normals.
    pub normals: Vec<Vec3>,
    /// Points placed on sharp edges.
    pub edge_positions: Vec<Vec3>,
    /// Their normals (those of the face each came from).
    pub edge_normals: Vec<Vec3>,
    /// Sharpness at each edge point.
    pub edge_sharpness: Vec<f32>,
    /// Points left where they were: their neighbourhood within R is degenerate (all duplicates
    /// of one position, or on one line), so no surface can be fitted to it.
    pub degenerate: usize,
    /// Points the passes left off the surface and [`stragglers::reproject`] put back
    /// (`Method::Sheets` only).
    pub stragglers: usize,
}

/// A neighbourhood whose second principal spread is under this share of its first is a line
/// (or one point): it has no surface to project onto.
const DEGENERATE_SPREAD: f32 = 1e-4;

/// Which points have a degenerate neighbourhood within `radius` (input units).
fn degenerate_neighbourhoods(f: &Field, radius: f32) -> Vec<bool> {
    (0..f.positions.len())
        .into_par_iter()
        .map_init(Default::default, |(nbrs, block), i| {
            let p = f.positions[i];
            f.tree.within_of_point(f.positions, i, radius, block, nbrs);
            if nbrs.len() < 3 {
                return true;
            }
            // Offsets from p keep the sums precise far from the origin.
            let (_, cov, _) =
                normals::covariance(nbrs.iter().map(|&j| f.positions[j as usize] - p));
            let (vals, _) = normals::sym_eigen(cov);
            vals[2] <= 0.0 || vals[1] <= DEGENERATE_SPREAD * vals[2]
        })
        .collect()
}

/// One point's smoothed position, normal and whether its kernel was cut.
fn moved(
    f: &Field,
    surface: &Surface,
    i: usize,
    params: &Params,
    barriers: Option<&Barriers>,
    k: &mut KernelScratch,
) -> (Vec3, Vec3, bool) {
    weights(f, surface, i, params, barriers, k);
    let others = k
        .nbrs
        .iter()
        .zip(&k.weights)
        .any(|(&j, &w)| j as usize != i && w > 0.0);
    if !others {
        // Nothing but the point itself kept weight (a sharpness pit, or a point far off the
        // surface): fall back to the isotropic Gaussian so it still moves.
        gaussian_weights(f, i, params.radius * f.delta, k);
    }
    let (p, n) = displace(f, i, k, params.fit, params.radius * f.delta);
    // A point that lost a neighbour to a barrier knows its side of the edge.
    (p, n, k.cut)
}

/// One smoothing pass over every point.
pub fn smooth_pass(
    f: &Field,
    params: &Params,
    barriers: Option<&Barriers>,
    progress: &Progress,
    step: &str,
) -> Vec<(Vec3, Vec3, bool)> {
    if params.method == Method::Sheets {
        let out = sheets_pass(f, params, progress, step);
        return out.into_iter().map(|(p, n, s, _)| (p, n, s)).collect();
    }
    let surface = f.surface();
    progress.map_indexed(f.positions.len(), step, |i| {
        thread_local!(static K: std::cell::RefCell<KernelScratch> = std::cell::RefCell::new(KernelScratch::new()));
        K.with(|k| {
            let mut k = k.borrow_mut();
            k.at = None;
            let mut out = moved(f, &surface, i, params, barriers, &mut k);
            for _ in 0..RECENTER_STEPS {
                if out.0.distance(k.origin(f, i).0) < RECENTER_MIN * f.delta {
                    break;
                }
                // Weights centred on a point far off the surface favour neighbours on its side
                // of it; refit from where the last step landed, as an MLS projection does.
                k.at = Some((out.0, out.1));
                let cut = out.2;
                out = moved(f, &surface, i, params, barriers, &mut k);
                out.2 |= cut;
            }
            out
        })
    })
}

/// One pass of [`Method::Sheets`]: each point moves onto the nearest sheet of its neighbourhood;
/// `sided` when it had more than one, and its crease (for edge points).
fn sheets_pass(
    f: &Field,
    params: &Params,
    progress: &Progress,
    step: &str,
) -> Vec<(Vec3, Vec3, bool, Option<edge_points::Crease>)> {
    let radius = params.radius * f.delta;
    let sphere = params.fit == Fit::Sphere;
    progress.map_indexed(f.positions.len(), step, |i| {
        thread_local!(static S: std::cell::RefCell<SheetScratch> = std::cell::RefCell::new(SheetScratch::default()));
        S.with(|s| {
            let mut s = s.borrow_mut();
            let p = f.positions[i];
            sheets::fit_point(&f.cloud, i, radius, sphere, &mut s);
            let sided = s.sheets.len() > 1;
            let crease = if sided {
                edge_points::crease_of(&s, p, f.delta, CREASE_COS)
            } else {
                None
            };
            match sheets::project(&s, p, CREASE_COS) {
                Some((x, n)) => (x, n, sided, crease),
                None => (p, f.normals[i], false, None),
            }
        })
    })
}

/// Smooths the field's cloud; radii in δ of the input. Works on the points in Morton order
/// and returns them in input order; each pass builds a tree over the moved points.
pub fn smooth(
    field: &Field,
    params: &Params,
    graph: Option<&EdgeGraph>,
    progress: &Progress,
) -> Smoothed {
    // Each point reads its neighbours; in Morton order they are near in memory as well, and on
    // a cloud in random order (area samples) the passes ran a quarter faster (docs/results.md).
    let order = spatial::spatial_order(field.positions);
    let take = |v: &[Vec3]| -> Vec<Vec3> { order.iter().map(|&i| v[i as usize]).collect() };
    let (pos, nrm) = (take(field.positions), take(field.normals));
    let sharp: Vec<f32> = if field.sharpness.len() == pos.len() {
        order.iter().map(|&i| field.sharpness[i as usize]).collect()
    } else {
        field.sharpness.to_vec()
    };
    let tree = KdTree::new(&pos);
    let ordered = Field::new(&pos, &nrm, &sharp, &tree, field.delta);
    let mut res = smooth_ordered(&ordered, params, graph, progress);
    let put = |v: &mut Vec<Vec3>| {
        let mut out = vec![Vec3::ZERO; v.len()];
        for (k, &i) in order.iter().enumerate() {
            out[i as usize] = v[k];
        }
        *v = out;
    };
    put(&mut res.positions);
    put(&mut res.normals);
    res
}

/// [`smooth`] with the points in the order given.
fn smooth_ordered(
    field: &Field,
    params: &Params,
    graph: Option<&EdgeGraph>,
    progress: &Progress,
) -> Smoothed {
    let (sharpness, delta) = (field.sharpness, field.delta);
    let barriers = graph.map(Barriers::new);
    let mut pos = field.positions.to_vec();
    let mut nrm = field.normals.to_vec();
    let mut sided = vec![false; pos.len()];
    // Each refit point's face, from the last refit round: edge points sit where two meet.
    let mut faces: Vec<Option<refit::Refit>> = vec![None; pos.len()];
    // Each point's crease in the last sheets pass: edge points start from it.
    let mut creases: Vec<Option<edge_points::Crease>> = vec![None; pos.len()];
    let stuck = degenerate_neighbourhoods(field, params.radius * delta);
    if params.method == Method::Sheets {
        // PCA normals blend what their k neighbours reach: the two faces of an edge, or both
        // faces of a plate thinner than the neighbourhood, where a point pushed inward by noise
        // tilts most. A sheet that trusted them dropped those points and moved outward. The
        // first pass starts from the normals of the sheets, which are fitted to positions.
        let f = Field::new(&pos, &nrm, sharpness, field.tree, delta);
        let out = sheets_pass(&f, params, progress, "smooth: normals");
        for (i, o) in out.into_iter().enumerate() {
            if !stuck[i] {
                nrm[i] = o.1;
            }
        }
    }
    let passes = params.iterations.max(1);
    let refits = if params.method == Method::Sheets {
        refit::ROUNDS
    } else {
        0
    };
    // Sheets: its passes, then wide refits of the near-edge points, then one more pass that
    // puts refit points back on their side of the creases.
    let total = passes + refits + usize::from(refits > 0);
    for it in 0..total {
        if (passes..passes + refits).contains(&it) {
            let guide = refit::Guide {
                input: field.positions,
                positions: &pos,
                normals: &nrm,
                delta,
            };
            let step = format!("refit {}/{refits}", it - passes + 1);
            let last = it + 1 == passes + refits;
            let r = params.radius * delta;
            let out = refit::refit(guide, &sided, r, last, progress, &step);
            if progress.is_cancelled() {
                break;
            }
            for (i, o) in out.into_iter().enumerate() {
                faces[i] = o.filter(|_| !stuck[i]);
                if let Some(o) = faces[i] {
                    (pos[i], nrm[i]) = (o.position, o.normal);
                }
            }
        } else {
            let moved;
            let tree = if it == 0 {
                field.tree
            } else {
                moved = KdTree::new(&pos);
                &moved
            };
            let f = Field::new(&pos, &nrm, sharpness, tree, delta);
            let step = format!("smooth {}/{total}", it + 1);
            let out = if params.method == Method::Sheets {
                sheets_pass(&f, params, progress, &step)
            } else {
                let out = smooth_pass(&f, params, barriers.as_ref(), progress, &step);
                out.into_iter().map(|(p, n, s)| (p, n, s, None)).collect()
            };
            if progress.is_cancelled() {
                break;
            }
            for (i, o) in out.into_iter().enumerate() {
                if !stuck[i] {
                    (pos[i], nrm[i], sided[i], creases[i]) = o;
                }
            }
        }
    }
    let mut res = Smoothed {
        degenerate: stuck.iter().filter(|&&d| d).count(),
        ..Smoothed::default()
    };
    let straggle = params.method == Method::Sheets;
    // One tree over the smoothed points for the edge points and the stragglers, when either runs.
    let tree = (params.place_edges || straggle).then(|| KdTree::new(&pos));
    if let Some(tree) = tree
        .as_ref()
        .filter(|_| params.place_edges && !progress.is_cancelled())
    {
        let f = Field::new(&pos, &nrm, sharpness, tree, delta);
        let placed = if params.method == Method::Sheets {
            let inputs = edge_points::Inputs {
                smoothed: &f.cloud,
                input: &field.cloud,
                creases: &creases,
                faces: &faces,
            };
            edge_points::place(&inputs, CREASE_COS, progress)
        } else {
            place_on_edges(&f, &sided, params.s_min, progress)
        };
        for (p, n, s) in placed {
            res.edge_positions.push(p);
            res.edge_normals.push(n);
            res.edge_sharpness.push(s);
        }
    }
    // After the edge points: it moves points on a crease along a face, off the crease line
    // the edge points start from (clean val coverage 84.3% → 76.6% when it ran first).
    if let Some(tree) = tree
        .as_ref()
        .filter(|_| straggle && !progress.is_cancelled())
    {
        res.stragglers = stragglers::reproject(&mut pos, &mut nrm, tree, &stuck, delta, progress);
    }
    res.positions = pos;
    res.normals = nrm;
    res
}

/// Clones the points with sharpness ≥ 0.5 whose kernel was cut by a barrier (`sided`: their
/// normal is that of one face) and moves each in its own tangent plane up the
/// sharpness gradient (probing the proxy surface) to a ridge; keeps clones that end on a
/// ridge above `s_min` within 4δ of where they started.
pub fn place_on_edges(
    f: &Field,
    sided: &[bool],
    s_min: f32,
    progress: &Progress,
) -> Vec<(Vec3, Vec3, f32)> {
    let surface = f.surface();
    let cand: Vec<usize> = (0..f.positions.len())
        .filter(|&i| f.sharpness[i] >= CLONE_MIN && sided[i])
        .collect();
    let h = 0.5 * f.delta;
    let out = progress.map_indexed(cand.len(), "place edges", |c| {
        thread_local!(static S: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default()));
        S.with(|s| {
            let mut s = s.borrow_mut();
            s.invalidate();
            let i = cand[c];
            let (start, n) = (f.positions[i], f.normals[i]);
            let (t1, t2) = n.any_orthonormal_pair();
            let mut val = |q: Vec3| {
                let pr = surface.project(q, n, &mut s);
                if pr.ok {
                    pr.value
                } else {
                    f32::NEG_INFINITY
                }
            };
            let mut p = start;
            let mut v = val(p);
            let mut step = h;
            for _ in 0..64 {
                let g = t1 * (val(p + t1 * h) - val(p - t1 * h))
                    + t2 * (val(p + t2 * h) - val(p - t2 * h));
                if !g.is_finite() || g.length_squared() < 1e-12 {
                    break;
                }
                let q = p + g.normalize() * step;
                let vq = val(q);
                if vq > v {
                    p = q;
                    v = vq;
                } else {
                    step *= 0.5;
                    if step < 0.05 * f.delta {
                        break;
                    }
                }
            }
            if v < s_min || p.distance(start) > CLONE_TRAVEL * f.delta {
                return None;
            }
            Some((snap_to_crease(f, start, n, p), n, v))
        })
    });
    out.into_iter().flatten().collect()
}

/// Moves `p` (on the plane through `start` with normal `n`) to the nearest point of the line
/// where that plane meets the plane fitted to the smoothed points across the edge (normals
/// more than 30° from `n`, within 3δ); unchanged when there is no such side or the line is
/// more than 2δ away.
fn snap_to_crease(f: &Field, start: Vec3, n: Vec3, p: Vec3) -> Vec3 {
    let cos = 30f32.to_radians().cos();
    let (mut sp, mut sn, mut k) = (Vec3::ZERO, Vec3::ZERO, 0);
    for j in f.tree.within(p, 3.0 * f.delta) {
        let nj = f.normals[j as usize];
        if nj.dot(n) < cos {
            sp += f.positions[j as usize];
            sn += nj;
            k += 1;
        }
    }
    if k < 3 {
        return p;
    }
    let (po, no) = (sp / k as f32, sn.normalize_or_zero());
    let dir = n.cross(no);
    if dir.length_squared() < 1e-6 {
        return p;
    }
    // The line's point nearest p: project p onto the first plane, then move across the
    // line direction within that plane until the second plane is met.
    let x0 = p + n * (n.dot(start) - n.dot(p));
    let u = n.cross(dir).normalize_or_zero();
    let denom = no.dot(u);
    if denom.abs() < 1e-3 {
        return p;
    }
    let x = x0 + u * ((no.dot(po) - no.dot(x0)) / denom);
    if x.distance(p) <= 2.0 * f.delta {
        x
    } else {
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`smooth`] on bare arrays: builds the tree and the field.
    fn smooth_arrays(
        positions: &[Vec3],
        normals: &[Vec3],
        sharpness: &[f32],
        delta: f32,
        params: &Params,
        graph: Option<&EdgeGraph>,
        progress: &Progress,
    ) -> Smoothed {
        let tree = KdTree::new(positions);
        let f = Field::new(positions, normals, sharpness, &tree, delta);
        smooth(&f, params, graph, progress)
    }
    use crate::core::sampling::{add_normal_noise, sample_uniform};
    use crate::core::shapes;
    use crate::core::spatial::delta;
    use crate::data::synth;

    fn rms_plane(ps: &[Vec3]) -> f32 {
        (ps.iter().map(|p| p.z * p.z).sum::<f32>() / ps.len() as f32).sqrt()
    }

    #[test]
    fn grid_weights_stop_at_a_sharpness_ridge() {
        let mut g = RadialGrid {
            rings: 10,
            spokes: 2,
            normal: Vec3::Z,
            tangent: Vec3::X,
            ..Default::default()
        };
        for i in 0..10 {
            for (j, dir) in [Vec3::X, -Vec3::X].into_iter().enumerate() {
                g.points.push(dir * (i as f32 + 0.5));
                // Spoke 0 crosses a ridge peaking at ring 5; spoke 1 stays smooth.
                g.values.push(if j == 0 {
                    (1.0 - (i as f32 - 5.0).abs() / 3.0).max(0.0)
                } else {
                    0.0
                });
            }
        }
        let mut w = Vec::new();
        grid_weights(&g, S_MIN, &mut w);
        for i in 0..10 {
            let (a, b) = (w[i * 2], w[i * 2 + 1]);
            if i >= 5 {
                assert_eq!(a, 0.0, "ring {i} is beyond the barrier");
            } else {
                assert!(a > 0.0);
            }
            assert!(b > 0.0, "the smooth spoke keeps weight at ring {i}");
        }
        // σ = ⅓ of the distance to the barrier point (ring 4, d = 4.5) on spoke 0.
        let want = (-(1.5f32 * 1.5) / (2.0 * 1.5 * 1.5)).exp();
        assert!((w[2] - want).abs() < 1e-3, "{} vs {want}", w[2]);
    }

    #[test]
    fn a_noisy_plane_gets_flatter_and_stays_a_plane() {
        let n = 80;
        let mut pts: Vec<Vec3> = (0..n * n)
            .map(|i| Vec3::new((i % n) as f32 * 0.1, (i / n) as f32 * 0.1, 0.0))
            .collect();
        let mut rng = crate::core::seed::run_rng(3);
        use rand_distr::{Distribution, Normal};
        let noise = Normal::new(0.0f32, 0.015).unwrap();
        for p in &mut pts {
            p.z = noise.sample(&mut rng);
        }
        let nrm = vec![Vec3::Z; pts.len()];
        let s = vec![0.0; pts.len()];
        let out = smooth_arrays(
            &pts,
            &nrm,
            &s,
            0.1,
            &Params::default(),
            None,
            &Progress::hidden(),
        );
        let inner = |ps: &[Vec3]| -> Vec<Vec3> {
            ps.iter()
                .copied()
                .filter(|p| p.x > 1.5 && p.x < 6.5 && p.y > 1.5 && p.y < 6.5)
                .collect()
        };
        let (before, after) = (rms_plane(&inner(&pts)), rms_plane(&inner(&out.positions)));
        assert!(after < 0.3 * before, "rms {before} -> {after}");
        assert!(out.edge_positions.is_empty());
        assert!(out.normals.iter().all(|n| n.dot(Vec3::Z) > 0.99));
    }

    /// Grid plane of n×n points 0.1 apart with Gaussian height noise `sigma`, exact normals.
    fn noisy_grid_plane(n: usize, sigma: f32, seed: u64) -> Vec<Vec3> {
        use rand_distr::{Distribution, Normal};
        let mut rng = crate::core::seed::run_rng(seed);
        let noise = Normal::new(0.0f32, sigma).unwrap();
        (0..n * n)
            .map(|i| {
                let z = noise.sample(&mut rng);
                Vec3::new((i % n) as f32 * 0.1, (i / n) as f32 * 0.1, z)
            })
            .collect()
    }

    #[test]
    fn regression_high_noise_is_not_held_back_by_neighbours_on_the_points_own_side() {
        // σ = 2δ: weights of the 3D distance favour neighbours lifted to the point's own side.
        // Measured rms ratios here: 0.12 (kernel) and 0.12 (Gaussian) with tangent-plane
        // weights, 0.16 for the Gaussian with 3D weights even with the refits.
        let pts = noisy_grid_plane(60, 0.2, 5);
        let nrm = vec![Vec3::Z; pts.len()];
        let s = vec![0.0; pts.len()];
        for method in [Method::Kernel, Method::LocalPlanes, Method::Sheets] {
            let params = Params {
                method,
                iterations: method.default_iterations(),
                place_edges: false,
                ..Params::default()
            };
            let out = smooth_arrays(&pts, &nrm, &s, 0.1, &params, None, &Progress::hidden());
            let inner = |ps: &[Vec3]| -> Vec<f32> {
                ps.iter()
                    .filter(|p| p.x > 1.5 && p.x < 4.5 && p.y > 1.5 && p.y < 4.5)
                    .map(|p| p.z)
                    .collect()
            };
            let rms = |v: Vec<f32>| (v.iter().map(|z| z * z).sum::<f32>() / v.len() as f32).sqrt();
            let (before, after) = (rms(inner(&pts)), rms(inner(&out.positions)));
            // Sheets fit six-parameter quadrics, so more variance: measured 0.153 here.
            let bound = if method == Method::Sheets { 0.2 } else { 0.15 };
            assert!(
                after < bound * before,
                "{method:?}: rms {before} -> {after}"
            );
        }
    }

    #[test]
    fn regression_an_outlier_too_far_for_a_sheet_is_put_back_on_the_surface() {
        // Val part 2000005 at 3δ kept its farthest sample (12.5δ of the clean cloud off) where
        // it was: within R its neighbours' weight was under a sheet's minimum, so it had none.
        let mut pts = noisy_grid_plane(60, 0.05, 3);
        let out_at = 30 * 60 + 30;
        // 7.7δ off a plane of spacing δ = 0.1: inside R = 8δ, but its few neighbours there
        // weigh too little for a sheet.
        pts[out_at].z = 0.77;
        let mut nrm = vec![Vec3::Z; pts.len()];
        nrm[out_at] = Vec3::new(0.6, 0.0, 0.8);
        let s = vec![0.0; pts.len()];
        let params = Params {
            method: Method::Sheets,
            iterations: Method::Sheets.default_iterations(),
            place_edges: false,
            ..Params::default()
        };
        let out = smooth_arrays(&pts, &nrm, &s, 0.1, &params, None, &Progress::hidden());
        let z = out.positions[out_at].z;
        assert!(z.abs() < 0.05, "the outlier ended {z} off the plane");
        assert!(out.stragglers >= 1);
        let worst = out
            .positions
            .iter()
            .map(|p| p.z.abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.1, "some point ended {worst} off the plane");
    }

    /// 6,000 samples of the unit sphere with 0.5δ of noise along the normals, their exact
    /// radial normals, and δ of the clean samples.
    fn noisy_unit_sphere() -> (crate::core::cloud::PointCloud, Vec<Vec3>, f32) {
        let mesh = crate::core::shapes::icosphere(1.0, 5);
        let mut cloud = crate::core::sampling::sample_uniform(&mesh, 6_000, 4);
        let tree = KdTree::new(&cloud.positions);
        let d = crate::core::spatial::delta(&cloud.positions, &tree);
        crate::core::sampling::add_normal_noise(&mut cloud, 0.5 * d, 6);
        let nrm: Vec<Vec3> = cloud.positions.iter().map(|p| p.normalize()).collect();
        (cloud, nrm, d)
    }

    #[test]
    fn the_sphere_fit_keeps_a_noisy_spheres_radius_where_the_plane_fit_shrinks_it() {
        let (cloud, nrm, d) = noisy_unit_sphere();
        let s = vec![0.0; cloud.len()];
        let radial = |ps: &[Vec3]| {
            let e: Vec<f32> = ps.iter().map(|p| p.length() - 1.0).collect();
            let mean = e.iter().sum::<f32>() / e.len() as f32;
            let abs = e.iter().map(|x| x.abs()).sum::<f32>() / e.len() as f32;
            (mean, abs)
        };
        let run = |fit| {
            let params = Params {
                fit,
                radius: 10.0,
                place_edges: false,
                method: Method::Kernel,
                iterations: DEFAULT_ITERATIONS,
                ..Params::default()
            };
            let out = smooth_arrays(
                &cloud.positions,
                &nrm,
                &s,
                d,
                &params,
                None,
                &Progress::hidden(),
            );
            radial(&out.positions)
        };
        let (_, before) = radial(&cloud.positions);
        let sheets = smooth_arrays(
            &cloud.positions,
            &nrm,
            &s,
            d,
            &Params {
                method: Method::Sheets,
                place_edges: false,
                ..Params::default()
            },
            None,
            &Progress::hidden(),
        );
        let (sheets_bias, sheets_abs) = radial(&sheets.positions);
        assert!(
            sheets_abs < 0.5 * before && sheets_bias.abs() < 0.25 * before,
            "sheets: radial error {before} -> {sheets_abs}, bias {sheets_bias}"
        );
        assert!(sheets.edge_positions.is_empty());
        let (plane_bias, _) = run(Fit::Plane);
        let (sphere_bias, sphere_abs) = run(Fit::Sphere);
        assert!(
            sphere_abs < 0.5 * before,
            "radial error {before} -> {sphere_abs}"
        );
        assert!(
            plane_bias < 0.0,
            "the plane fit moves points inside: {plane_bias}"
        );
        assert!(
            sphere_bias.abs() < 0.25 * plane_bias.abs(),
            "shrinkage: sphere {sphere_bias}, plane {plane_bias}"
        );
    }

    #[test]
    fn regression_a_sphere_a_thousand_times_smaller_is_smoothed_alike() {
        // Every length is in δ, so the result should not depend on the units: the jets' ridge
        // was absolute, and a part 0.23 units across came out flattened (docs/results.md).
        let (cloud, nrm, d) = noisy_unit_sphere();
        let s = vec![0.0; cloud.len()];
        let radial_error = |scale: f32| {
            let pos: Vec<Vec3> = cloud.positions.iter().map(|&p| p * scale).collect();
            let params = Params {
                place_edges: false,
                ..Params::default()
            };
            let out = smooth_arrays(
                &pos,
                &nrm,
                &s,
                d * scale,
                &params,
                None,
                &Progress::hidden(),
            );
            let sum: f32 = out
                .positions
                .iter()
                .map(|p| (p.length() / scale - 1.0).abs())
                .sum();
            sum / pos.len() as f32
        };
        let (unit, small) = (radial_error(1.0), radial_error(1e-3));
        assert!(
            (small - unit).abs() < 0.1 * unit,
            "radial error {unit} at scale 1, {small} at scale 0.001"
        );
    }

    /// Mean and max distance to the exact cube surface of half-side 0.5.
    fn cube_error(ps: &[Vec3]) -> (f32, f32) {
        let d: Vec<f32> = ps
            .iter()
            .map(|p| {
                let q = p.abs() - Vec3::splat(0.5);
                if q.max_element() > 0.0 {
                    q.max(Vec3::ZERO).length()
                } else {
                    -q.max_element()
                }
            })
            .collect();
        (
            d.iter().sum::<f32>() / d.len() as f32,
            d.iter().copied().fold(0.0, f32::max),
        )
    }

    #[test]
    fn on_a_noisy_cube_the_kernel_keeps_edges_that_isotropic_smoothing_rounds() {
        let mesh = shapes::cube(0.5);
        let mut c = sample_uniform(&mesh, 30_000, 7);
        let tree = KdTree::new(&c.positions);
        let d = delta(&c.positions, &tree);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d);
        add_normal_noise(&mut c, 1.5 * d, 8);
        let nrm = c.normals.clone().unwrap();
        let d = delta(&c.positions, &KdTree::new(&c.positions));
        let run = |method, place_edges| {
            let p = Params {
                method,
                place_edges,
                iterations: DEFAULT_ITERATIONS,
                ..Default::default()
            };
            smooth_arrays(&c.positions, &nrm, &gt, d, &p, None, &Progress::hidden())
        };
        // Error of the points within 4δ of an edge.
        let near: Vec<usize> = (0..gt.len()).filter(|&i| gt[i] > 0.0).collect();
        let err = |ps: &[Vec3]| cube_error(&near.iter().map(|&i| ps[i]).collect::<Vec<_>>()).0;
        let m0 = err(&c.positions);
        let iso = run(Method::GraphAnd, false); // no graph: isotropic Gaussian
        let ours = run(Method::Kernel, true);
        let (mi, mk) = (err(&iso.positions), err(&ours.positions));
        eprintln!("near-edge error: noisy {m0}, isotropic {mi}, kernel {mk}");
        for (lo, hi) in [(0.75, 1.01), (0.5, 0.75), (0.0, 0.5)] {
            let sel: Vec<usize> = (0..gt.len())
                .filter(|&i| gt[i] > lo && gt[i] <= hi)
                .collect();
            let e = |ps: &[Vec3]| cube_error(&sel.iter().map(|&i| ps[i]).collect::<Vec<_>>());
            eprintln!(
                "gt ({lo},{hi}] n={} noisy {:?} iso {:?} kernel {:?}",
                sel.len(),
                e(&c.positions),
                e(&iso.positions),
                e(&ours.positions)
            );
        }
        eprintln!(
            "clones {} err {:?}",
            ours.edge_positions.len(),
            cube_error(&ours.edge_positions)
        );
        assert!(mk < 0.8 * m0, "noise {m0} -> kernel {mk}");
        assert!(mk < 0.8 * mi, "kernel {mk} vs isotropic {mi}");
        assert!(!ours.edge_positions.is_empty());
        // Clones land near the true edges and near the surface.
        let within2 = ours
            .edge_positions
            .iter()
            .filter(|p| feats.iter().any(|f| f.distance(**p) < 2.0 * d))
            .count();
        let surf = cube_error(&ours.edge_positions).0 / d;
        assert!(
            within2 as f32 > 0.8 * ours.edge_positions.len() as f32,
            "{within2} of {} clones within 2δ of an edge",
            ours.edge_positions.len()
        );
        assert!(surf < 0.75, "clones' mean surface error {surf}δ");
    }

    #[test]
    fn the_result_does_not_depend_on_the_input_order() {
        let mut c = sample_uniform(&shapes::cube(0.5), 4_000, 3);
        let d = delta(&c.positions, &KdTree::new(&c.positions));
        add_normal_noise(&mut c, 1.0 * d, 4);
        let nrm = c.normals.clone().unwrap();
        let p = Params::default();
        let a = smooth_arrays(&c.positions, &nrm, &[], d, &p, None, &Progress::hidden());
        // Reversed, then every other point first.
        let perm: Vec<usize> = (0..c.positions.len())
            .rev()
            .filter(|i| i % 2 == 0)
            .chain((0..c.positions.len()).rev().filter(|i| i % 2 == 1))
            .collect();
        let pos: Vec<Vec3> = perm.iter().map(|&i| c.positions[i]).collect();
        let nrm2: Vec<Vec3> = perm.iter().map(|&i| nrm[i]).collect();
        let b = smooth_arrays(&pos, &nrm2, &[], d, &p, None, &Progress::hidden());
        for (k, &i) in perm.iter().enumerate() {
            assert!(
                a.positions[i].distance(b.positions[k]) < 1e-4 * d,
                "point {i}: {} against {}",
                a.positions[i],
                b.positions[k]
            );
        }
        assert_eq!(a.edge_positions.len(), b.edge_positions.len());
    }

    #[test]
    fn duplicates_and_a_line_are_left_unmoved_and_counted_by_both_methods() {
        let (mut pos, mut nrm) = (Vec::new(), Vec::new());
        for i in 0..30 {
            for j in 0..30 {
                let z = ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
                pos.push(Vec3::new(i as f32 * 0.05, j as f32 * 0.05, 0.01 * z));
                nrm.push(Vec3::Z);
            }
        }
        pos.extend(std::iter::repeat_n(Vec3::splat(20.0), 7));
        pos.extend((0..25).map(|k| Vec3::new(-20.0 + k as f32 * 0.05, -20.0, 0.0)));
        nrm.resize(pos.len(), Vec3::Z);
        let s = vec![0.0; pos.len()];
        let d = 0.05;
        for method in [Method::Kernel, Method::Sheets] {
            let params = Params {
                method,
                iterations: method.default_iterations(),
                ..Params::default()
            };
            let out = smooth_arrays(&pos, &nrm, &s, d, &params, None, &Progress::hidden());
            assert_eq!(out.degenerate, 32, "{method:?}");
            assert_eq!(&out.positions[900..], &pos[900..], "{method:?}");
            assert!(rms_plane(&out.positions[..900]) < 0.5 * rms_plane(&pos[..900]));
        }
    }

    #[test]
    fn on_a_noisy_cube_sheets_keep_edges_and_place_points_on_them() {
        let mesh = shapes::cube(0.5);
        let mut c = sample_uniform(&mesh, 30_000, 7);
        let tree = KdTree::new(&c.positions);
        let d0 = delta(&c.positions, &tree);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d0);
        add_normal_noise(&mut c, 1.5 * d0, 8);
        let d = delta(&c.positions, &KdTree::new(&c.positions));
        // PCA normals, blurred near the edges, as a scan would have them.
        let ctree = KdTree::new(&c.positions);
        let truth = c.normals.clone().unwrap();
        let nrm = normals::pca_toward(&c.positions, &ctree, 30, &truth, &Progress::hidden());
        let run = |method| {
            let p = Params {
                method,
                iterations: method.default_iterations(),
                ..Default::default()
            };
            smooth_arrays(&c.positions, &nrm, &gt, d, &p, None, &Progress::hidden())
        };
        // Points whose clean sample lies within 2δ of an edge.
        let near: Vec<usize> = (0..gt.len()).filter(|&i| gt[i] > 0.5).collect();
        let err = |ps: &[Vec3]| cube_error(&near.iter().map(|&i| ps[i]).collect::<Vec<_>>()).0;
        let kernel = run(Method::Kernel);
        let ours = run(Method::Sheets);
        let (m0, mk, ms) = (
            err(&c.positions),
            err(&kernel.positions),
            err(&ours.positions),
        );
        let (all_k, all_s) = (
            cube_error(&kernel.positions).0,
            cube_error(&ours.positions).0,
        );
        let edge_d: Vec<f32> = ours
            .edge_positions
            .iter()
            .map(|p| {
                feats
                    .iter()
                    .map(|f| f.distance(*p))
                    .fold(f32::INFINITY, f32::min)
                    / d0
            })
            .collect();
        let edge_mean = edge_d.iter().sum::<f32>() / edge_d.len().max(1) as f32;
        eprintln!(
            "near-edge error / δ0: noisy {}, kernel {}, sheets {}; all: kernel {}, sheets {}; \
             {} edge points, mean distance to the edges {edge_mean}δ0",
            m0 / d0,
            mk / d0,
            ms / d0,
            all_k / d0,
            all_s / d0,
            edge_d.len()
        );
        // Measured: near edges 0.15δ0 against the kernel's 0.85δ0, all points 0.113δ0 against
        // 0.260δ0, 1,971 edge points 0.28δ0 from the edges on average.
        assert!(ms < 0.3 * mk, "near edges: kernel {mk}, sheets {ms}");
        assert!(
            all_s < 0.7 * all_k,
            "all points: kernel {all_k}, sheets {all_s}"
        );
        assert!(
            edge_d.len() > 1000 && edge_mean < 0.5,
            "{} edge points, mean {edge_mean}δ",
            edge_d.len()
        );
    }

    #[test]
    fn regression_a_thin_plates_faces_are_not_pushed_outward() {
        // Two faces 7δ apart with 1.5δ noise: the 30 nearest neighbours of a point pushed
        // inward reach the other face, so its PCA normal tilts, and a sheet that trusted those
        // normals lost the inward points and moved outward.
        let (n, step) = (70, 0.1f32);
        let thick = 7.0 * step;
        let mut rng = crate::core::seed::run_rng(11);
        use rand::Rng;
        use rand_distr::{Distribution, Normal};
        let noise = Normal::new(0.0f32, 1.5 * step).unwrap();
        let mut pos = Vec::new();
        for (z, up) in [(0.0, -1.0f32), (thick, 1.0)] {
            for i in 0..n * n {
                let (u, v) = ((i % n) as f32, (i / n) as f32);
                let j = Vec3::new(rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5, 0.0);
                let h = up * noise.sample(&mut rng);
                pos.push(Vec3::new(u * step, v * step, z + h) + j * step);
            }
        }
        let tree = KdTree::new(&pos);
        let nrm = normals::compute(&pos, &tree, 30, &Progress::hidden());
        let d = delta(&pos, &tree);
        let p = Params {
            method: Method::Sheets,
            iterations: Method::Sheets.default_iterations(),
            place_edges: false,
            ..Default::default()
        };
        let out = smooth_arrays(&pos, &nrm, &[], d, &p, None, &Progress::hidden());
        let inner = |k: usize| {
            let q = out.positions[k];
            let c = n as f32 * step * 0.5;
            (q.x - c).abs() < 0.3 * c && (q.y - c).abs() < 0.3 * c
        };
        for (face, z, up) in [(0..n * n, 0.0, -1.0f32), (n * n..2 * n * n, thick, 1.0)] {
            let ks: Vec<usize> = face.filter(|&k| inner(k)).collect();
            let bias = ks
                .iter()
                .map(|&k| up * (out.positions[k].z - z))
                .sum::<f32>()
                / ks.len() as f32
                / step;
            let err = ks
                .iter()
                .map(|&k| (out.positions[k].z - z).abs())
                .sum::<f32>()
                / ks.len() as f32
                / step;
            eprintln!(
                "face at {z}: bias {bias}δ, mean error {err}δ over {}",
                ks.len()
            );
            assert!(
                bias.abs() < 0.1 && err < 0.3,
                "face at {z}: bias {bias}δ, error {err}δ"
            );
        }
    }
}
