//! Edge-graph extraction from the sharpness field (thesis §3.3.4, Algorithm 5): corners from
//! the covariance of sharp neighbours, a traversal along sharpness ridges with candidates
//! sampled on a small radial grid, then back-projection and tangent-plane smoothing.

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::core::distance::point_segment;
use crate::core::kernel::exp_neg;
use crate::core::mls::Scratch;
use crate::core::normals::{covariance, sym_eigen};
use crate::core::progress::Progress;
use crate::features::field::Field;
use crate::local::grid::{self, GridParams, RadialGrid};

/// How the edge graph is built.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum EdgeMethod {
    /// The edge points of the default smoothing (where the one-sided surfaces of two faces
    /// meet), linked along the creases (`chains`). Reads no sharpness. The default: its
    /// vertices lie on the creases (docs/results.md, #14).
    #[default]
    Creases,
    /// Algorithm 5: a traversal along the ridges of the sharpness field (§3.3.4).
    Trace,
}

impl EdgeMethod {
    /// True when the method reads the sharpness field.
    pub fn needs_sharpness(self) -> bool {
        self == EdgeMethod::Trace
    }
}

/// Most traversals started from one corner.
const MAX_CORNER_EDGES: usize = 8;

/// Extraction settings; lengths in δ.
#[derive(Debug, Clone, Copy)]
pub struct EdgeParams {
    /// Sharpness above which a point counts as sharp; candidates on the grid need 0.6× this
    /// (the interpolated field peaks lower than the points' own values).
    pub threshold: f32,
    /// Step length r_n: radius of the candidate grid.
    pub step: f32,
    /// Radius r_v of the visited capsule around each graph segment.
    pub visited_radius: f32,
    /// Radius of the covariance ball and of corner clusters.
    pub corner_radius: f32,
    /// Second-to-first eigenvalue ratio of the sharp neighbours' covariance above which a
    /// sharp point is near a corner.
    pub corner_ratio: f32,
    /// Tangent-plane smoothing passes over the graph.
    pub smoothing: usize,
}

/// Default sharpness threshold of edge points.
pub const DEFAULT_THRESHOLD: f32 = 0.35;
/// Default step length r_n, in δ.
pub const DEFAULT_STEP: f32 = 3.0;

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            threshold: DEFAULT_THRESHOLD,
            step: DEFAULT_STEP,
            visited_radius: 2.0,
            corner_radius: 6.0,
            corner_ratio: 0.35,
            smoothing: 10,
        }
    }
}

/// A graph of sharp feature curves: vertices with normals and a corner flag, and segments.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EdgeGraph {
    /// Vertex positions.
    pub points: Vec<Vec3>,
    /// Vertex normals (of the surface at the vertex).
    pub normals: Vec<Vec3>,
    /// True for corner vertices.
    pub corner: Vec<bool>,
    /// Segments as vertex index pairs.
    pub edges: Vec<[u32; 2]>,
}

/// A barrier plane at an edge-graph vertex: it contains the edge tangent and the surface
/// normal; `chain` numbers the graph edge (corner-to-corner run) it belongs to.
#[derive(Debug, Clone, Copy)]
pub struct Barrier {
    /// A point on the plane (the graph vertex).
    pub point: Vec3,
    /// Unit plane normal, consistently oriented along its chain.
    pub normal: Vec3,
    /// Graph edge number.
    pub chain: u32,
}

impl EdgeGraph {
    fn push(&mut self, p: Vec3, n: Vec3, corner: bool) -> u32 {
        self.points.push(p);
        self.normals.push(n);
        self.corner.push(corner);
        (self.points.len() - 1) as u32
    }

    /// Neighbour lists of every vertex.
    pub fn adjacency(&self) -> Vec<Vec<u32>> {
        let mut adj = vec![Vec::new(); self.points.len()];
        for &[a, b] in &self.edges {
            adj[a as usize].push(b);
            adj[b as usize].push(a);
        }
        adj
    }

    /// The graph's edges as ordered vertex runs between corners, junctions and ends
    /// (closed loops start and end at the same vertex).
    pub fn chains(&self) -> Vec<Vec<u32>> {
        let adj = self.adjacency();
        let node = |v: usize| self.corner[v] || adj[v].len() != 2;
        let mut used = std::collections::HashSet::new();
        let key = |a: u32, b: u32| (a.min(b), a.max(b));
        let mut chains = Vec::new();
        let walk = |start: u32, next: u32, used: &mut std::collections::HashSet<(u32, u32)>| {
            let mut run = vec![start];
            let (mut prev, mut cur) = (start, next);
            used.insert(key(prev, cur));
            loop {
                run.push(cur);
                if node(cur as usize) || cur == start {
                    break;
                }
                let Some(&nx) = adj[cur as usize]
                    .iter()
                    .find(|&&w| w != prev && !used.contains(&key(cur, w)))
                else {
                    break;
                };
                used.insert(key(cur, nx));
                (prev, cur) = (cur, nx);
            }
            run
        };
        for (v, nbrs) in adj.iter().enumerate() {
            if node(v) {
                for &w in nbrs {
                    if !used.contains(&key(v as u32, w)) {
                        chains.push(walk(v as u32, w, &mut used));
                    }
                }
            }
        }
        for (v, nbrs) in adj.iter().enumerate() {
            for &w in nbrs {
                if !used.contains(&key(v as u32, w)) {
                    chains.push(walk(v as u32, w, &mut used));
                }
            }
        }
        chains
    }

    /// Barrier planes at every non-corner vertex, oriented consistently along each chain.
    pub fn barriers(&self) -> Vec<Barrier> {
        let mut out = Vec::new();
        for (c, run) in self.chains().iter().enumerate() {
            for k in 0..run.len() {
                let v = run[k] as usize;
                if self.corner[v] && run.len() > 2 {
                    continue;
                }
                let a = self.points[run[k.saturating_sub(1)] as usize];
                let b = self.points[run[(k + 1).min(run.len() - 1)] as usize];
                let m = (b - a).cross(self.normals[v]).normalize_or_zero();
                if m != Vec3::ZERO {
                    out.push(Barrier {
                        point: self.points[v],
                        normal: m,
                        chain: c as u32,
                    });
                }
            }
        }
        out
    }

    /// PLY bytes: `vertex` (x y z nx ny nz corner) and `edge` (vertex1 vertex2).
    pub fn to_ply(&self, ascii: bool) -> Vec<u8> {
        crate::io::graph::to_ply(&self.view(), ascii)
    }

    /// OBJ text: `v` lines, then one `l` polyline per chain.
    pub fn to_obj(&self) -> String {
        crate::io::graph::to_obj(&self.view(), &self.chains())
    }

    fn view(&self) -> crate::io::graph::GraphView<'_> {
        crate::io::graph::GraphView {
            points: &self.points,
            normals: &self.normals,
            corner: &self.corner,
            edges: &self.edges,
        }
    }
}

/// Corner positions: sharp points whose sharp neighbours do not fit a line, clustered.
fn corners(f: &Field, p: &EdgeParams) -> Vec<Vec3> {
    let r = p.corner_radius * f.delta;
    let sharp: Vec<usize> = (0..f.positions.len())
        .filter(|&i| f.sharpness[i] > p.threshold)
        .collect();
    let mut cand: Vec<(usize, f32)> = sharp
        .par_iter()
        .filter_map(|&i| {
            let nb: Vec<Vec3> = f
                .tree
                .within(f.positions[i], r)
                .into_iter()
                .filter(|&j| f.sharpness[j as usize] > p.threshold)
                .map(|j| f.positions[j as usize])
                .collect();
            if nb.len() < 6 {
                return None;
            }
            let (_, cov, _) = covariance(nb.iter().copied());
            let (vals, _) = sym_eigen(cov);
            let ratio = vals[1] / vals[2].max(1e-30);
            (ratio > p.corner_ratio).then_some((i, ratio))
        })
        .collect();
    cand.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut taken = vec![false; cand.len()];
    let mut out = Vec::new();
    for k in 0..cand.len() {
        if taken[k] {
            continue;
        }
        let seed = f.positions[cand[k].0];
        let (mut sum, mut n) = (Vec3::ZERO, 0);
        for m in k..cand.len() {
            let q = f.positions[cand[m].0];
            if !taken[m] && q.distance(seed) <= r {
                taken[m] = true;
                sum += q;
                n += 1;
            }
        }
        if n >= 4 {
            out.push((sum / n as f32, n));
        }
    }
    // Merge clusters whose centroids are closer than the radius.
    let mut merged: Vec<(Vec3, usize)> = Vec::new();
    for (c, n) in out {
        match merged.iter_mut().find(|(m, _)| m.distance(c) <= r) {
            Some((m, k)) => {
                *m = (*m * *k as f32 + c * n as f32) / (*k + n) as f32;
                *k += n;
            }
            None => merged.push((c, n)),
        }
    }
    merged.into_iter().map(|(c, _)| c).collect()
}

struct Tracer<'a> {
    f: &'a Field<'a>,
    surface: crate::core::mls::Surface<'a>,
    p: EdgeParams,
    visited: Vec<f32>,
    graph: EdgeGraph,
    corners: Vec<u32>,
    mls: Scratch,
    grid: RadialGrid,
    buf: Vec<u32>,
    /// Graph vertices hashed by cells of `cell` (1.25 r_n), for joins and corner checks.
    cells: HashMap<[i32; 3], Vec<u32>>,
    cell: f32,
    linked: HashSet<(u32, u32)>,
    degree: Vec<u32>,
    /// Steps left; bounds the traversal on fields whose sharp band is wide.
    budget: usize,
}

impl Tracer<'_> {
    fn key(&self, p: Vec3) -> [i32; 3] {
        (p / self.cell).floor().as_ivec3().to_array()
    }

    fn add_vertex(&mut self, p: Vec3, n: Vec3, corner: bool) -> u32 {
        let v = self.graph.push(p, n, corner);
        self.degree.push(0);
        let k = self.key(p);
        self.cells.entry(k).or_default().push(v);
        v
    }

    /// Removes the last vertex, which no segment uses.
    fn pop_vertex(&mut self) {
        if let Some(p) = self.graph.points.pop() {
            self.graph.normals.pop();
            self.graph.corner.pop();
            self.degree.pop();
            let k = self.key(p);
            if let Some(vs) = self.cells.get_mut(&k) {
                vs.pop();
            }
        }
    }

    /// Graph vertices within one cell size of `p`.
    fn nearby(&self, p: Vec3) -> Vec<u32> {
        let k = self.key(p);
        let mut out = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(vs) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        out.extend(
                            vs.iter().copied().filter(|&v| {
                                self.graph.points[v as usize].distance(p) <= self.cell
                            }),
                        );
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    fn visited_at(&mut self, q: Vec3) -> f32 {
        self.f
            .tree
            .within_into(q, 1.5 * self.f.delta, &mut self.buf);
        if self.buf.is_empty() {
            return 1.0;
        }
        self.buf
            .iter()
            .map(|&i| self.visited[i as usize])
            .sum::<f32>()
            / self.buf.len() as f32
    }

    fn mark(&mut self, a: Vec3, b: Vec3) {
        let rv = self.p.visited_radius * self.f.delta;
        let mid = (a + b) * 0.5;
        self.f
            .tree
            .within_into(mid, a.distance(b) * 0.5 + rv, &mut self.buf);
        for &i in &self.buf {
            if point_segment(self.f.positions[i as usize], a, b) <= rv {
                self.visited[i as usize] = 1.0;
            }
        }
    }

    fn connect(&mut self, a: u32, b: u32) {
        self.graph.edges.push([a, b]);
        self.linked.insert((a.min(b), a.max(b)));
        self.degree[a as usize] += 1;
        self.degree[b as usize] += 1;
        let (pa, pb) = (self.graph.points[a as usize], self.graph.points[b as usize]);
        self.mark(pa, pb);
    }

    /// True when a sharp, unvisited point lies within one step of `q`.
    fn has_open_sharp(&mut self, q: Vec3) -> bool {
        self.f
            .tree
            .within_into(q, self.p.step * self.f.delta, &mut self.buf);
        self.buf.iter().any(|&i| {
            self.f.sharpness[i as usize] > self.p.threshold && self.visited[i as usize] < 0.5
        })
    }

    /// Extends a graph edge from vertex `from` until it closes, meets a corner or dead-ends;
    /// returns the number of segments added.
    fn extend(&mut self, from: u32, start: u32) -> usize {
        let rn = self.p.step * self.f.delta;
        let params = GridParams {
            radius: rn,
            rings: 3,
            spokes: 24,
            angle: 0.0,
        };
        let first = self.graph.points.len();
        let mut cur = from;
        let mut prev: Option<Vec3> = None;
        let mut steps = 0;
        while steps < 100_000 {
            let pc = self.graph.points[cur as usize];
            // A corner ahead, or the start point, completes the edge.
            let heading = prev.map(|q| pc - q);
            let target = self
                .corners
                .iter()
                .copied()
                .chain((steps >= 3).then_some(start))
                .filter(|&c| c != cur && !(steps < 2 && c == from))
                .find(|&c| {
                    let q = self.graph.points[c as usize];
                    q.distance(pc) <= 1.25 * rn
                        && heading.is_none_or(|h| h.dot(q - pc) > 0.0)
                        && !self.linked.contains(&(cur.min(c), cur.max(c)))
                });
            if let Some(c) = target {
                self.connect(cur, c);
                return steps + 1;
            }
            let n = self.graph.normals[cur as usize];
            grid::unfold_into(&self.surface, pc, n, &params, &mut self.mls, &mut self.grid);
            let ring = params.rings - 1;
            let mut best: Option<(f32, Vec3, Vec3)> = None;
            for j in 0..params.spokes {
                let k = ring * params.spokes + j;
                let (q, s) = (self.grid.points[k], self.grid.values[k]);
                if s > self.p.threshold && best.is_none_or(|b| s > b.0) && self.visited_at(q) < 0.5
                {
                    best = Some((s, q, self.grid.normals[k]));
                }
            }
            let Some((_, q, nq)) = best else {
                // Dead end: join a nearby vertex of another edge, if any.
                let join = self
                    .nearby(pc)
                    .into_iter()
                    .filter(|&v| self.degree[v as usize] > 0 || self.graph.corner[v as usize])
                    .filter(|&v| v != cur && ((v as usize) < first || v == from))
                    .filter(|&v| v != from || steps > 2)
                    .map(|v| (v, self.graph.points[v as usize].distance(pc)))
                    .filter(|&(_, d)| d <= 1.25 * rn)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((v, _)) = join {
                    if steps > 0 {
                        self.connect(cur, v);
                        return steps + 1;
                    }
                }
                return steps;
            };
            self.budget = self.budget.saturating_sub(1);
            if self.budget == 0 {
                return steps;
            }
            // Never stack vertices: reaching an existing one joins it and ends the edge.
            let close = self
                .nearby(q)
                .into_iter()
                .find(|&v| v != cur && self.graph.points[v as usize].distance(q) < 0.5 * rn);
            if let Some(v) = close {
                if !self.linked.contains(&(cur.min(v), cur.max(v))) {
                    self.connect(cur, v);
                    return steps + 1;
                }
                return steps;
            }
            let v = self.add_vertex(q, nq, false);
            self.connect(cur, v);
            prev = Some(pc);
            cur = v;
            steps += 1;
        }
        steps
    }
}

/// Extracts the edge graph of an oriented cloud with a sharpness field.
pub fn extract(f: &Field, p: &EdgeParams, progress: &Progress) -> EdgeGraph {
    let mut t = Tracer {
        f,
        surface: f.surface(),
        p: *p,
        visited: vec![0.0; f.positions.len()],
        graph: EdgeGraph::default(),
        corners: Vec::new(),
        mls: grid::spoke_scratch(),
        grid: RadialGrid::default(),
        buf: Vec::new(),
        cells: HashMap::new(),
        cell: 1.25 * p.step * f.delta,
        linked: HashSet::new(),
        degree: Vec::new(),
        budget: 0,
    };
    for c in corners(f, p) {
        t.mls.invalidate();
        let pr = t.surface.project(c, Vec3::Z, &mut t.mls);
        // Orient by the nearest input normal.
        let near = f.tree.knn(c, 1);
        let n0 = near
            .first()
            .map_or(Vec3::Z, |&(i, _)| f.normals[i as usize]);
        let n = if pr.normal.dot(n0) < 0.0 {
            -pr.normal
        } else {
            pr.normal
        };
        let pt = if pr.ok { pr.point } else { c };
        let v = t.add_vertex(pt, n, true);
        t.corners.push(v);
    }
    let mut order: Vec<usize> = (0..f.positions.len())
        .filter(|&i| f.sharpness[i] > p.threshold)
        .collect();
    order.sort_by(|&a, &b| f.sharpness[b].total_cmp(&f.sharpness[a]).then(a.cmp(&b)));
    let total = order.len().max(1);
    t.budget = 64 + order.len();
    let mut cursor = 0;
    let mut exhausted = vec![false; t.corners.len()];
    let mut tries = vec![0usize; t.corners.len()];
    loop {
        if progress.is_cancelled() {
            break;
        }
        let corner = (0..t.corners.len()).find(|&k| {
            !exhausted[k] && {
                let q = t.graph.points[t.corners[k] as usize];
                t.has_open_sharp(q)
            }
        });
        if let Some(k) = corner {
            let c = t.corners[k];
            t.mls.invalidate();
            tries[k] += 1;
            // A corner has few edges; the cap ends fringe retries.
            if t.extend(c, c) == 0 || tries[k] >= MAX_CORNER_EDGES {
                exhausted[k] = true;
            }
            continue;
        }
        while cursor < order.len() && t.visited[order[cursor]] >= 0.5 {
            cursor += 1;
        }
        let Some(&i) = order.get(cursor) else {
            break;
        };
        progress.report("edges", cursor as f32 / total as f32);
        t.mls.invalidate();
        let pr = t.surface.project(f.positions[i], f.normals[i], &mut t.mls);
        let v = t.add_vertex(pr.point, pr.normal, false);
        let a = t.extend(v, v);
        let b = t.extend(v, v);
        // The start may sit farther than r_v from its projection; never pick it again.
        t.visited[i] = 1.0;
        if a + b == 0 {
            // A lone sharp point: drop its vertex (the last one added) and mark it.
            t.pop_vertex();
            let q = f.positions[i];
            t.mark(q, q);
            t.visited[i] = 1.0;
        }
    }
    let mut g = t.graph;
    prune_spurs(&mut g, 2);
    drop_isolated(&mut g);
    back_project(f, &mut g);
    smooth_graph(&mut g, p.smoothing);
    g
}

/// Removes dangling runs of at most `max_segments` segments (spurs left by starts at the
/// fringe of a sharp band), repeatedly.
fn prune_spurs(g: &mut EdgeGraph, max_segments: usize) {
    for _ in 0..3 {
        let adj = g.adjacency();
        let dangling = |v: u32| adj[v as usize].len() == 1 && !g.corner[v as usize];
        let mut drop = std::collections::HashSet::new();
        for run in g.chains() {
            let (a, b) = (run[0], run[run.len() - 1]);
            let isolated = dangling(a) && dangling(b);
            if run.len() - 1 <= max_segments && (dangling(a) || dangling(b)) && !isolated
                || isolated && run.len() - 1 <= max_segments
            {
                for w in run.windows(2) {
                    drop.insert((w[0].min(w[1]), w[0].max(w[1])));
                }
            }
        }
        if drop.is_empty() {
            break;
        }
        g.edges
            .retain(|&[a, b]| !drop.contains(&(a.min(b), a.max(b))));
    }
}

/// Removes vertices that no segment uses.
fn drop_isolated(g: &mut EdgeGraph) {
    let mut used = vec![false; g.points.len()];
    for &[a, b] in &g.edges {
        used[a as usize] = true;
        used[b as usize] = true;
    }
    let mut map = vec![u32::MAX; g.points.len()];
    let mut out = EdgeGraph::default();
    for v in 0..g.points.len() {
        if used[v] {
            map[v] = out.push(g.points[v], g.normals[v], g.corner[v]);
        }
    }
    out.edges = g
        .edges
        .iter()
        .map(|&[a, b]| [map[a as usize], map[b as usize]])
        .collect();
    *g = out;
}

/// Moves graph vertices along their normals by the Gaussian-interpolated offsets of nearby
/// input points from the proxy surface, undoing the proxy's rounding of edges.
fn back_project(f: &Field, g: &mut EdgeGraph) {
    let surface = f.surface();
    let sigma = f.delta;
    let moved: Vec<Vec3> = (0..g.points.len())
        .into_par_iter()
        .map_init(Scratch::default, |s, v| {
            let (p, n) = (g.points[v], g.normals[v]);
            let (mut sw, mut so) = (0.0f32, 0.0f32);
            for j in f.tree.within(p, 3.0 * sigma) {
                let q = f.positions[j as usize];
                s.invalidate();
                let pr = surface.project(q, f.normals[j as usize], s);
                if !pr.ok {
                    continue;
                }
                let w = exp_neg(-q.distance_squared(p) / (2.0 * sigma * sigma));
                sw += w;
                so += w * (q - pr.point).dot(n);
            }
            if sw > 0.0 {
                p + n * (so / sw)
            } else {
                p
            }
        })
        .collect();
    g.points = moved;
}

/// Taubin smoothing of the polylines in each vertex's tangent plane; corners stay fixed.
fn smooth_graph(g: &mut EdgeGraph, passes: usize) {
    let adj = g.adjacency();
    for pass in 0..2 * passes {
        let lambda = if pass % 2 == 0 { 0.5 } else { -0.53 };
        let next: Vec<Vec3> = (0..g.points.len())
            .map(|v| {
                let p = g.points[v];
                if g.corner[v] || adj[v].len() != 2 {
                    return p;
                }
                let avg = adj[v].iter().map(|&w| g.points[w as usize]).sum::<Vec3>()
                    / adj[v].len() as f32;
                let n = g.normals[v];
                let d = avg - p;
                p + lambda * (d - n * d.dot(n))
            })
            .collect();
        g.points = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;
    use crate::core::spatial::{delta, KdTree};
    use crate::data::synth;

    #[test]
    fn a_cube_gives_eight_corners_and_twelve_edges_on_its_true_edges() {
        let mesh = shapes::cube(1.0);
        let c = sample_uniform(&mesh, 30_000, 3);
        let tree = KdTree::new(&c.positions);
        let d = delta(&c.positions, &tree);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d);
        let nrm = c.normals.clone().unwrap();
        let f = Field::new(&c.positions, &nrm, &gt, &tree, d);
        let g = extract(&f, &EdgeParams::default(), &Progress::hidden());
        let corners = g.corner.iter().filter(|&&c| c).count();
        assert_eq!(corners, 8, "corners");
        let near = g
            .points
            .iter()
            .filter(|p| feats.iter().any(|f| f.distance(**p) < d))
            .count();
        assert!(
            near as f32 >= 0.6 * g.points.len() as f32,
            "{near} of {} vertices within 1δ of an edge",
            g.points.len()
        );
        let near2 = g
            .points
            .iter()
            .filter(|p| feats.iter().any(|f| f.distance(**p) < 2.0 * d))
            .count();
        assert!(
            near2 as f32 >= 0.9 * g.points.len() as f32,
            "{near2} of {} vertices within 2δ of an edge",
            g.points.len()
        );
        let chains = g.chains();
        assert!(chains.len() >= 12, "{} graph edges", chains.len());
        // Every true edge is covered: its midpoint is near the graph.
        for f in &feats {
            if let synth::Feature::Segment(a, b) = f {
                let m = (*a + *b) * 0.5;
                let dist = g
                    .edges
                    .iter()
                    .map(|&[u, v]| point_segment(m, g.points[u as usize], g.points[v as usize]))
                    .fold(f32::INFINITY, f32::min);
                assert!(dist < 3.0 * d, "edge midpoint {m} is {dist} from the graph");
            }
        }
        let ply = g.to_ply(true);
        let text = String::from_utf8_lossy(&ply);
        assert!(text.contains("element edge"));
        assert_eq!(
            g.to_obj().lines().filter(|l| l.starts_with("l ")).count(),
            chains.len()
        );
    }

    /// Regression: a start point farther than r_v from its own projection (heavy noise) was
    /// never marked visited and was picked again forever, stacking vertices.
    #[test]
    fn regression_start_far_from_its_projection_is_not_picked_again() {
        let mesh = shapes::cube(1.0);
        let mut c = sample_uniform(&mesh, 8_000, 9);
        let tree = KdTree::new(&c.positions);
        let d = delta(&c.positions, &tree);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d);
        crate::core::sampling::add_normal_noise(&mut c, 4.0 * d, 10);
        let tree = KdTree::new(&c.positions);
        let nrm = c.normals.clone().unwrap();
        let f = Field::new(&c.positions, &nrm, &gt, &tree, d);
        let p = EdgeParams::default();
        let g = extract(&f, &p, &Progress::hidden());
        let sharp = gt.iter().filter(|&&s| s > p.threshold).count();
        assert!(
            g.points.len() <= sharp,
            "{} vertices for {sharp} sharp points",
            g.points.len()
        );
        // No two vertices stacked on one another.
        for (a, pa) in g.points.iter().enumerate() {
            for pb in &g.points[a + 1..] {
                assert!(pa.distance(*pb) > 1e-6, "stacked vertices at {pa}");
            }
        }
    }
}
