//! The edge graph of placed edge points (those smoothing puts on creases): vertices one per δ
//! along the creases, each linked to its nearest vertex ahead and behind along the local
//! direction of the edge points; runs shorter than a few δ are dropped.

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
    let keep_vertex = large_components(verts.len(), &edges);
    // Renumber the kept vertices.
    let mut index = vec![u32::MAX; verts.len()];
    let mut g = EdgeGraph::default();
    for (v, &k) in keep_vertex.iter().enumerate() {
        if k {
            index[v] = g.points.len() as u32;
            g.points.push(verts[v]);
            g.normals.push(normals[keep[v]]);
        }
    }
    g.edges = edges
        .iter()
        .filter(|[a, _]| keep_vertex[*a as usize])
        .map(|&[a, b]| [index[a as usize], index[b as usize]])
        .collect();
    let mut degree = vec![0u32; g.points.len()];
    for &[a, b] in &g.edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    g.corner = degree.iter().map(|&d| d >= 3).collect();
    g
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
}
