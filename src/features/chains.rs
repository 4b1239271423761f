//! The edge graph of placed edge points (those smoothing puts on creases): vertices one per δ
//! along the creases, each linked to its nearest vertex ahead and behind along the local
//! direction of the edge points; chain ends joined where their lines meet (corners, gaps, an
//! edge running into another); runs shorter than a few δ are dropped.

use std::collections::HashSet;

use glam::Vec3;

use crate::core::normals;
use crate::core::spatial::{self, KdTree};
use crate::features::edges::EdgeGraph;

/// Vertices are thinned to the first in each cube of this side, in δ.
const SPACING: f32 = 1.0;

/// The edge direction at a vertex is the principal axis of the edge points within this, in δ.
const DIRECTION_RADIUS: f32 = 3.0;

/// A vertex links to vertices within this, in δ.
const LINK_RADIUS: f32 = 2.5;

/// ... that lie within 60° (this cosine) of the edge direction, ahead or behind.
const LINK_COS: f32 = 0.5;

/// Connected runs of fewer vertices than this are dropped: a few edge points off a fillet or
/// noise, not an edge.
const MIN_VERTICES: usize = 5;

/// The edge graph of the edge points `points` with normals `normals`; δ in input units.
pub fn link(points: &[Vec3], normals: &[Vec3], delta: f32) -> EdgeGraph {
    if points.is_empty() {
        return EdgeGraph::default();
    }
    let all = KdTree::new(points);
    let keep = spatial::first_per_cube(points.iter().copied(), SPACING * delta);
    let verts: Vec<Vec3> = keep.iter().map(|&i| points[i]).collect();
    let dirs: Vec<Vec3> = verts
        .iter()
        .map(|&v| {
            let nb = all.within(v, DIRECTION_RADIUS * delta);
            let (_, cov, _) = normals::covariance(nb.iter().map(|&j| points[j as usize] - v));
            // Ascending: the last axis is the principal one.
            normals::sym_eigen(cov).1[2]
        })
        .collect();
    let tree = KdTree::new(&verts);
    let mut edges: HashSet<[u32; 2]> = HashSet::new();
    for (a, (&v, &e)) in verts.iter().zip(&dirs).enumerate() {
        let mut ahead: Option<(f32, u32)> = None;
        let mut behind: Option<(f32, u32)> = None;
        for b in tree.within(v, LINK_RADIUS * delta) {
            let d = verts[b as usize] - v;
            let len = d.length();
            if b as usize == a || len <= 0.0 {
                continue;
            }
            let along = d.dot(e) / len;
            let slot = if along >= LINK_COS {
                &mut ahead
            } else if along <= -LINK_COS {
                &mut behind
            } else {
                continue;
            };
            if slot.is_none_or(|(l, _)| len < l) {
                *slot = Some((len, b));
            }
        }
        for (_, b) in ahead.into_iter().chain(behind) {
            let a = a as u32;
            edges.insert([a.min(b), a.max(b)]);
        }
    }
    let mut edges: Vec<[u32; 2]> = edges.into_iter().collect();
    edges.sort_unstable();
    let mut full = EdgeGraph {
        normals: keep.iter().map(|&i| normals[i]).collect(),
        corner: vec![false; verts.len()],
        points: verts,
        edges,
    };
    // Pieces of one edge join before small pieces are dropped.
    close_corners(&mut full, delta);
    let keep_vertex = large_components(full.points.len(), &full.edges);
    // Renumber the kept vertices.
    let mut index = vec![u32::MAX; full.points.len()];
    let mut g = EdgeGraph::default();
    for (v, &k) in keep_vertex.iter().enumerate() {
        if k {
            index[v] = g.points.len() as u32;
            g.points.push(full.points[v]);
            g.normals.push(full.normals[v]);
            g.corner.push(full.corner[v]);
        }
    }
    g.edges = full
        .edges
        .iter()
        .filter(|[a, _]| keep_vertex[*a as usize])
        .map(|&[a, b]| [index[a as usize], index[b as usize]])
        .collect();
    g
}

/// Chain ends within this of where they would meet, in δ, are joined there: the faces' crease
/// ends a few δ before a corner, where a third face enters the neighbourhood. On the val parts
/// (clean), 8δ / 12δ / 16δ covered 0.905 / 0.917 / 0.921 of the curves, with 0.972 / 0.966 /
/// 0.961 of the graph's length within 1.5δ of them (docs/results.md).
const CORNER_REACH: f32 = 12.0;

/// ... when their lines pass within this of each other, in δ.
const CORNER_GAP: f32 = 1.0;

/// Ends facing each other along one line (within this angle's cosine) are bridged directly.
const BRIDGE_COS: f32 = 0.94;

/// Vertices this many steps apart along the graph are one chain: its two ends are not joined.
const SAME_CHAIN_STEPS: usize = 24;

/// How a chain end is joined.
enum Join {
    /// To another end (by its index among the ends), at a corner vertex where their lines cross.
    Crossing(usize, Vec3),
    /// Straight to another end facing it on the same line.
    Bridge(usize),
    /// To a vertex of the chain its line runs into.
    Into(u32),
}

/// A corner vertex made by `close_corners`: the crossings it stands for, summed.
struct Corner {
    sum: Vec3,
    count: f32,
    vertex: u32,
}

/// Joins chain ends where their lines meet within `CORNER_REACH`: two or more ends at a new
/// corner vertex where their lines cross (or a chain's vertex its line runs into), and ends on
/// one line across a gap to each other.
fn close_corners(g: &mut EdgeGraph, delta: f32) {
    let adj = g.adjacency();
    let reach = CORNER_REACH * delta;
    let gap = CORNER_GAP * delta;
    // Each end with its outward direction, from the vertex a few steps back.
    let ends: Vec<(u32, Vec3)> = (0..g.points.len())
        .filter(|&v| adj[v].len() == 1)
        .filter_map(|v| {
            let (mut prev, mut cur) = (v as u32, adj[v][0]);
            for _ in 0..3 {
                let Some(&nx) = adj[cur as usize].iter().find(|&&w| w != prev) else {
                    break;
                };
                if adj[cur as usize].len() != 2 {
                    break;
                }
                (prev, cur) = (cur, nx);
            }
            let d = (g.points[v] - g.points[cur as usize]).normalize_or_zero();
            (d != Vec3::ZERO).then_some((v as u32, d))
        })
        .collect();
    // Vertices within SAME_CHAIN_STEPS of each end along the graph.
    let near_along = |v: u32| -> HashSet<u32> {
        let mut seen: HashSet<u32> = HashSet::from([v]);
        let mut front = vec![v];
        for _ in 0..SAME_CHAIN_STEPS {
            let mut next = Vec::new();
            for &u in &front {
                for &w in &adj[u as usize] {
                    if seen.insert(w) {
                        next.push(w);
                    }
                }
            }
            front = next;
        }
        seen
    };
    let along: Vec<HashSet<u32>> = ends.iter().map(|&(v, _)| near_along(v)).collect();
    // (gap, end, join): pairs of ends, then ends into vertices.
    let mut joins: Vec<(f32, usize, Join)> = Vec::new();
    for (a, &(va, da)) in ends.iter().enumerate() {
        let pa = g.points[va as usize];
        for (b, &(vb, db)) in ends.iter().enumerate().skip(a + 1) {
            let pb = g.points[vb as usize];
            if pa.distance(pb) > 2.0 * reach || along[a].contains(&vb) {
                continue;
            }
            let dd = da.dot(db);
            if dd < -BRIDGE_COS {
                // One line, ends facing each other: bridge if b lies ahead of a on it.
                let w = pb - pa;
                let s = w.dot(da);
                if s > 0.0 && s <= reach && (w - da * s).length() < gap {
                    joins.push(((w - da * s).length(), a, Join::Bridge(b)));
                }
                continue;
            }
            if dd.abs() > BRIDGE_COS {
                continue;
            }
            // Closest points of the two lines pa + s da and pb + u db.
            let w = pa - pb;
            let (e, f) = (da.dot(w), db.dot(w));
            let den = 1.0 - dd * dd;
            let s = (dd * f - e) / den;
            let u = (f - dd * e) / den;
            let lo = -gap;
            if !(lo..=reach).contains(&s) || !(lo..=reach).contains(&u) {
                continue;
            }
            let (qa, qb) = (pa + da * s, pb + db * u);
            let miss = qa.distance(qb);
            if miss < gap {
                joins.push((miss, a, Join::Crossing(b, (qa + qb) * 0.5)));
            }
        }
    }
    let tree = KdTree::new(&g.points);
    for (a, &(va, da)) in ends.iter().enumerate() {
        let pa = g.points[va as usize];
        let mut best: Option<(f32, u32)> = None;
        for w in tree.within(pa + da * (0.5 * reach), 0.5 * reach + gap) {
            if along[a].contains(&w) {
                continue;
            }
            let d = g.points[w as usize] - pa;
            let s = d.dot(da);
            if s > 0.0
                && s <= reach
                && (d - da * s).length() < gap
                && best.is_none_or(|(b, _)| s < b)
            {
                best = Some((s, w));
            }
        }
        if let Some((s, w)) = best {
            // Ranked after every crossing of two ends (their gaps are below `gap`).
            joins.push((gap + s, a, Join::Into(w)));
        }
    }
    joins.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut used = vec![false; ends.len()];
    let mut corners: Vec<Corner> = Vec::new();
    for (_, a, join) in joins {
        let va = ends[a].0;
        match join {
            Join::Crossing(b, at) => {
                // Ends not joined yet meet at the corner vertex made nearby, else at a new one;
                // a third end joins a corner two others made.
                let free: Vec<usize> = [a, b].into_iter().filter(|&e| !used[e]).collect();
                let near = corners
                    .iter()
                    .position(|c| (c.sum / c.count).distance(at) < 2.0 * gap);
                let k = match (free.len(), near) {
                    (1 | 2, Some(k)) => k,
                    (2, None) => {
                        let n = (g.normals[va as usize] + g.normals[ends[b].0 as usize])
                            .normalize_or_zero();
                        g.points.push(at);
                        g.normals.push(n);
                        g.corner.push(true);
                        corners.push(Corner {
                            sum: Vec3::ZERO,
                            count: 0.0,
                            vertex: g.points.len() as u32 - 1,
                        });
                        corners.len() - 1
                    }
                    _ => continue,
                };
                corners[k].sum += at;
                corners[k].count += 1.0;
                for e in free {
                    g.edges.push([ends[e].0, corners[k].vertex]);
                    used[e] = true;
                }
            }
            Join::Bridge(b) if !used[a] && !used[b] => {
                g.edges.push([va, ends[b].0]);
                (used[a], used[b]) = (true, true);
            }
            Join::Into(w) if !used[a] => {
                g.edges.push([va, w]);
                used[a] = true;
            }
            _ => {}
        }
    }
    for c in corners {
        g.points[c.vertex as usize] = c.sum / c.count;
    }
    let mut degree = vec![0u32; g.points.len()];
    for &[a, b] in &g.edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    for (c, &d) in g.corner.iter_mut().zip(&degree) {
        *c |= d >= 3;
    }
}

/// Per vertex, whether its connected component has at least `MIN_VERTICES` vertices.
fn large_components(n: usize, edges: &[[u32; 2]]) -> Vec<bool> {
    let roots = spatial::components(n, edges.iter().copied());
    let mut size = vec![0usize; n];
    for &r in &roots {
        size[r as usize] += 1;
    }
    roots
        .iter()
        .map(|&r| size[r as usize] >= MIN_VERTICES)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_along_a_line_make_one_chain_and_a_stray_cluster_is_dropped() {
        let mut pts: Vec<Vec3> = (0..100)
            .map(|k| Vec3::new(0.025 + k as f32 * 0.05, 0.0, 0.0))
            .collect();
        pts.extend((0..3).map(|k| Vec3::new(2.0, 3.0 + k as f32 * 0.05, 0.0)));
        let nrm = vec![Vec3::Z; pts.len()];
        let g = link(&pts, &nrm, 0.1);
        // Vertices one per 0.1 along x, in one chain without branches.
        assert!(g.points.iter().all(|p| p.y == 0.0), "stray cluster kept");
        assert_eq!(g.points.len(), 50);
        assert_eq!(g.edges.len(), 49);
        assert!(g.corner.iter().all(|&c| !c));
    }

    /// Edge points every δ/2 from `a` towards `b`, stopping `short` before `b`.
    fn run_to(a: Vec3, b: Vec3, short: f32) -> Vec<Vec3> {
        let n = ((b - a).length() - short) / 0.05;
        (0..n as usize)
            .map(|k| a + (b - a).normalize() * (k as f32 * 0.05))
            .collect()
    }

    #[test]
    fn three_edges_that_stop_short_of_their_corner_meet_there() {
        // A cube corner at the origin; the creases stop 0.5 (5δ) before it.
        let ends = [Vec3::X, Vec3::Y, Vec3::Z];
        let pts: Vec<Vec3> = ends
            .iter()
            .flat_map(|&e| run_to(e * 3.0, Vec3::ZERO, 0.5))
            .collect();
        let g = link(&pts, &vec![Vec3::Z; pts.len()], 0.1);
        let corners: Vec<Vec3> = (0..g.points.len())
            .filter(|&v| g.corner[v])
            .map(|v| g.points[v])
            .collect();
        assert_eq!(corners.len(), 1, "corners {corners:?}");
        assert!(corners[0].length() < 0.05, "corner at {}", corners[0]);
        let degree = g
            .edges
            .iter()
            .filter(|e| {
                g.points[e[0] as usize] == corners[0] || g.points[e[1] as usize] == corners[0]
            })
            .count();
        assert_eq!(degree, 3);
        assert_eq!(g.chains().len(), 3);
    }

    #[test]
    fn a_gap_along_one_edge_is_bridged_and_parallel_edges_are_not_joined() {
        // Along x with a gap of 0.6 (6δ) in the middle, and a parallel run 0.3 (3δ) away.
        let mut pts = run_to(Vec3::ZERO, Vec3::X * 2.0, 0.0);
        pts.retain(|p| (p.x - 1.0).abs() > 0.3);
        let parallel = run_to(Vec3::new(0.0, 0.3, 0.0), Vec3::new(0.8, 0.3, 0.0), 0.0);
        pts.extend(&parallel);
        let g = link(&pts, &vec![Vec3::Z; pts.len()], 0.1);
        let roots = spatial::components(g.points.len(), g.edges.iter().copied());
        let pts = &g.points;
        let on_x = |y: f32| (0..pts.len()).filter(move |&v| (pts[v].y - y).abs() < 1e-4);
        let first = roots[on_x(0.0).next().unwrap()];
        assert!(
            on_x(0.0).all(|v| roots[v] == first),
            "the gap was not bridged"
        );
        assert!(
            on_x(0.3).all(|v| roots[v] != first),
            "a parallel edge was joined"
        );
        assert!(g.corner.iter().all(|&c| !c));
    }
}
