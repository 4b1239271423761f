//! Segmentation into smooth patches (thesis §3.3.3, Algorithm 4): flood fill that does not
//! expand from points near sharp edges, optionally only across pairs of points that give
//! each other non-zero smoothing weight; near-edge points then take the nearest patch.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::core::progress::Progress;
use crate::core::spatial::KdTree;
use crate::features::field::Field;
use crate::features::smooth::{self, KernelScratch};
use crate::local::grid::GridParams;

/// How neighbouring points are joined.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum SegmentMethod {
    /// Algorithm 4: any neighbour within the radius.
    Flood,
    /// Only neighbours that have non-zero anisotropic smoothing weight for each other.
    #[default]
    Weights,
}

/// Segmentation settings; lengths in δ.
#[derive(Debug, Clone, Copy)]
pub struct SegmentParams {
    /// Flood-fill neighbourhood radius.
    pub radius: f32,
    /// Points whose neighbourhood holds sharpness above this do not expand (flood fill; the
    /// weights rule uses s_min, since the kernel weights already stop at ridges).
    pub threshold: f32,
    /// Patches smaller than this many points are merged into their neighbours.
    pub min_patch: usize,
    /// Joining rule.
    pub method: SegmentMethod,
    /// Smoothing-kernel radius for [`SegmentMethod::Weights`].
    pub kernel_radius: f32,
}

/// Default flood-fill radius, in δ.
pub const DEFAULT_RADIUS: f32 = 4.0;
/// Default smallest patch, in points.
pub const DEFAULT_MIN_PATCH: usize = 30;

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            radius: DEFAULT_RADIUS,
            threshold: 0.3,
            min_patch: DEFAULT_MIN_PATCH,
            method: SegmentMethod::Weights,
            kernel_radius: smooth::DEFAULT_RADIUS,
        }
    }
}

/// Per-point neighbour lists within the flood radius (CSR), filtered by the joining rule.
fn links(f: &Field, p: &SegmentParams, progress: &Progress) -> (Vec<usize>, Vec<u32>) {
    let r = p.radius * f.delta;
    let lists: Vec<Vec<u32>> = match p.method {
        SegmentMethod::Flood => progress.map_indexed(f.positions.len(), "segment", |i| {
            let mut v = f.tree.within(f.positions[i], r);
            v.sort_unstable();
            v
        }),
        SegmentMethod::Weights => {
            let surface = f.surface();
            let grid = GridParams::new(p.kernel_radius * f.delta);
            let r2 = r * r;
            progress.map_indexed(f.positions.len(), "segment weights", |i| {
                thread_local!(static K: std::cell::RefCell<KernelScratch> = std::cell::RefCell::new(KernelScratch::new()));
                K.with(|k| {
                    let mut k = k.borrow_mut();
                    smooth::kernel_weights(f, &surface, i, &grid, smooth::S_MIN, &mut k);
                    let pi = f.positions[i];
                    k.nbrs
                        .iter()
                        .zip(&k.weights)
                        .filter(|&(&j, &w)| {
                            w > 0.0 && f.positions[j as usize].distance_squared(pi) <= r2
                        })
                        .map(|(&j, _)| j)
                        .collect()
                })
            })
        }
    };
    let mut off = Vec::with_capacity(lists.len() + 1);
    off.push(0);
    let mut flat = Vec::new();
    for l in &lists {
        flat.extend_from_slice(l);
        off.push(flat.len());
    }
    (off, flat)
}

/// A `patch` id for every point, numbered by size (0 = largest).
pub fn segment(f: &Field, p: &SegmentParams, progress: &Progress) -> Vec<u32> {
    let n = f.positions.len();
    let (off, flat) = links(f, p, progress);
    let nb = |i: usize| &flat[off[i]..off[i + 1]];
    let t = match p.method {
        SegmentMethod::Flood => p.threshold,
        SegmentMethod::Weights => smooth::S_MIN,
    };
    let linked = |a: usize, b: usize| {
        p.method == SegmentMethod::Flood || nb(b).binary_search(&(a as u32)).is_ok()
    };
    const NONE: u32 = u32::MAX;
    let mut patch = vec![NONE; n];
    let mut visited = vec![false; n];
    let mut queue = VecDeque::new();
    let mut next = 0u32;
    for seed in 0..n {
        if visited[seed] || f.sharpness[seed] > t {
            continue;
        }
        visited[seed] = true;
        queue.push_back(seed);
        while let Some(a) = queue.pop_front() {
            patch[a] = next;
            if nb(a).iter().any(|&j| f.sharpness[j as usize] > t) {
                continue;
            }
            for &j in nb(a) {
                let j = j as usize;
                if !visited[j] && linked(a, j) {
                    visited[j] = true;
                    queue.push_back(j);
                }
            }
        }
        next += 1;
    }
    let mut size = vec![0usize; next as usize];
    for &q in &patch {
        if q != NONE {
            size[q as usize] += 1;
        }
    }
    for q in &mut patch {
        if *q != NONE && size[*q as usize] < p.min_patch {
            *q = NONE;
        }
    }
    // Nearest-neighbour rule for everything left.
    let keep: Vec<usize> = (0..n).filter(|&i| patch[i] != NONE).collect();
    if keep.is_empty() {
        return vec![0; n];
    }
    let pts: Vec<_> = keep.iter().map(|&i| f.positions[i]).collect();
    let tree = KdTree::new(&pts);
    let fill: Vec<(usize, u32)> = (0..n)
        .filter(|&i| patch[i] == NONE)
        .map(|i| {
            let near = tree.knn(f.positions[i], 1);
            (i, near.first().map_or(0, |&(k, _)| patch[keep[k as usize]]))
        })
        .collect();
    for (i, q) in fill {
        patch[i] = q;
    }
    // Renumber by size, largest first (ties by first point).
    let mut count = vec![(0usize, usize::MAX); next as usize];
    for (i, &q) in patch.iter().enumerate() {
        let c = &mut count[q as usize];
        c.0 += 1;
        c.1 = c.1.min(i);
    }
    let mut ids: Vec<u32> = (0..next).filter(|&q| count[q as usize].0 > 0).collect();
    ids.sort_by(|&a, &b| {
        let (ca, cb) = (count[a as usize], count[b as usize]);
        cb.0.cmp(&ca.0).then(ca.1.cmp(&cb.1))
    });
    let mut map = vec![0u32; next as usize];
    for (new, &old) in ids.iter().enumerate() {
        map[old as usize] = new as u32;
    }
    patch.iter().map(|&q| map[q as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::{add_normal_noise, sample_uniform};
    use crate::core::shapes;
    use crate::core::spatial::delta;
    use crate::data::synth;

    #[test]
    fn a_cube_splits_into_its_six_faces() {
        let mesh = shapes::cube(1.0);
        let mut c = sample_uniform(&mesh, 20_000, 4);
        let tree = KdTree::new(&c.positions);
        let d = delta(&c.positions, &tree);
        let feats = synth::mesh_features(&mesh, synth::DIHEDRAL_DEGREES);
        let gt = synth::ground_truth_segments(&c.positions, &feats, d);
        add_normal_noise(&mut c, 1.0 * d, 5);
        let tree = KdTree::new(&c.positions);
        let nrm = c.normals.clone().unwrap();
        let f = Field::new(&c.positions, &nrm, &gt, &tree, d);
        for method in [SegmentMethod::Flood, SegmentMethod::Weights] {
            let p = SegmentParams {
                method,
                ..Default::default()
            };
            let patch = segment(&f, &p, &Progress::hidden());
            let mut sizes = vec![0; 64];
            for &q in &patch {
                sizes[q.min(63) as usize] += 1;
            }
            eprintln!("{method:?} sizes {:?}", &sizes[..10]);
            let k = patch.iter().copied().max().unwrap() + 1;
            assert_eq!(k, 6, "{method:?}");
            // Each patch is one face: its points share the dominant normal axis.
            for q in 0..k {
                let mut axis = [0usize; 6];
                for (i, _) in patch.iter().enumerate().filter(|(_, &x)| x == q) {
                    let p = c.positions[i];
                    let a = (0..3)
                        .max_by(|&x, &y| p[x].abs().total_cmp(&p[y].abs()))
                        .unwrap();
                    axis[a * 2 + (p[a] > 0.0) as usize] += 1;
                }
                let total: usize = axis.iter().sum();
                let top = *axis.iter().max().unwrap();
                assert!(
                    top as f32 > 0.97 * total as f32,
                    "{method:?} patch {q}: {axis:?}"
                );
            }
        }
    }
}
