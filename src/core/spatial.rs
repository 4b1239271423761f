//! k-d tree over point positions (kiddo v6): k-NN and fixed-radius queries (one query per
//! block of nearby points, when the queries are the tree's own points), and δ.

use std::num::NonZero;
use std::sync::atomic::{AtomicU64, Ordering};

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rand::Rng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::core::seed::run_rng;

/// A static k-d tree over a cloud's positions; items are point indices.
pub struct KdTree {
    tree: ImmutableKdTree<f32, 3>,
    len: usize,
    /// Unique per tree in this process: a [`BlockScratch`] knows whose candidates it holds.
    id: u64,
}

/// Consecutive points per block of [`KdTree::within_of_point`].
const BLOCK: usize = 8;

/// Per-thread buffers of [`KdTree::within_of_point`]: the candidates of the last block.
#[derive(Default)]
pub struct BlockScratch {
    /// (tree id, radius bits, block) of the candidates held.
    key: Option<(u64, u32, usize)>,
    /// Whether the block was compact enough to share one query.
    shared: bool,
    cand: Vec<u32>,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

static NEXT_TREE_ID: AtomicU64 = AtomicU64::new(0);

impl KdTree {
    /// Builds the tree; positions must be finite (see [`crate::core::cloud::PointCloud::validate`]).
    pub fn new(positions: &[Vec3]) -> Self {
        let pts: Vec<[f32; 3]> = positions.iter().map(|p| p.to_array()).collect();
        // new_from_slice only fails for more than u32::MAX items, which the readers reject.
        let tree = ImmutableKdTree::new_from_slice(&pts).expect("point count fits in u32");
        Self {
            tree,
            len: positions.len(),
            id: NEXT_TREE_ID.fetch_add(1, Ordering::Relaxed),
        }
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no points are indexed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Indices and squared distances of the `k` nearest points to `q`, nearest first.
    pub fn knn(&self, q: Vec3, k: usize) -> Vec<(u32, f32)> {
        let Some(k) = NonZero::new(k.min(self.len)) else {
            return Vec::new();
        };
        self.tree
            .query(&q.to_array())
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute()
            .into_iter()
            .map(|r| (r.item, r.distance))
            .collect()
    }

    /// Appends to `out` the indices of all points within `radius` of `q`, unsorted.
    pub fn within_into(&self, q: Vec3, radius: f32, out: &mut Vec<u32>) {
        out.clear();
        self.tree
            .query(&q.to_array())
            .within::<SquaredEuclidean<f32>>(radius * radius)
            .unsorted()
            .visit(|r| out.push(r.item));
    }

    /// [`Self::within_into`] of `positions[i]`, where `positions` are the points the tree was
    /// built on, in the order given (Morton order keeps a block's points together): one tree
    /// query over radius + the block's extent per block of consecutive points, filtered per
    /// point. The same set as `within_into`, in another order. A 100,000-point cloud at 8δ
    /// answered in 2.5 µs per plain query (docs/results.md).
    pub fn within_of_point(
        &self,
        positions: &[Vec3],
        i: usize,
        radius: f32,
        s: &mut BlockScratch,
        out: &mut Vec<u32>,
    ) {
        let block = i / BLOCK;
        let key = (self.id, radius.to_bits(), block);
        if s.key != Some(key) {
            s.key = Some(key);
            let pts = &positions[block * BLOCK..((block + 1) * BLOCK).min(positions.len())];
            let (lo, hi) = pts
                .iter()
                .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &p| {
                    (lo.min(p), hi.max(p))
                });
            let centre = (lo + hi) / 2.0;
            let extent = (hi - lo).length() / 2.0;
            // A block spread wider than the radius (a jump of the Morton curve) would fetch
            // more candidates than it saves.
            s.shared = extent <= radius;
            if s.shared {
                self.within_into(centre, radius + extent, &mut s.cand);
                s.x.clear();
                s.y.clear();
                s.z.clear();
                for &j in &s.cand {
                    let q = positions[j as usize];
                    s.x.push(q.x);
                    s.y.push(q.y);
                    s.z.push(q.z);
                }
            }
        }
        if !s.shared {
            self.within_into(positions[i], radius, out);
            return;
        }
        let (p, r2) = (positions[i], radius * radius);
        // Branch-free: about half the candidates pass, in no pattern a branch could predict.
        out.clear();
        out.resize(s.cand.len(), 0);
        let mut n = 0;
        for (&j, ((&x, &y), &z)) in s.cand.iter().zip(s.x.iter().zip(&s.y).zip(&s.z)) {
            let (dx, dy, dz) = (x - p.x, y - p.y, z - p.z);
            out[n] = j;
            n += usize::from(dx * dx + dy * dy + dz * dz <= r2);
        }
        out.truncate(n);
    }

    /// Indices of all points within `radius` of `q`, unsorted.
    pub fn within(&self, q: Vec3, radius: f32) -> Vec<u32> {
        let mut out = Vec::new();
        self.within_into(q, radius, &mut out);
        out
    }
}

/// δ: the median distance from a point to its nearest other point (input units).
pub fn delta(positions: &[Vec3], tree: &KdTree) -> f32 {
    if positions.len() < 2 {
        return 0.0;
    }
    let mut d: Vec<f32> = positions
        .par_iter()
        .map(|p| tree.knn(*p, 2).get(1).map_or(0.0, |r| r.1.sqrt()))
        .collect();
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// A seeded uniform sample of a stream of points (Algorithm R: every point is kept with equal
/// chance), for δ of a cloud read in chunks and never held whole.
pub struct DeltaSample {
    points: Vec<Vec3>,
    seen: u64,
    cap: usize,
    rng: Pcg64Mcg,
}

impl DeltaSample {
    /// An empty sample that keeps at most `cap` points; the same stream gives the same sample.
    pub fn new(cap: usize) -> Self {
        DeltaSample {
            points: Vec::with_capacity(cap.min(1 << 20)),
            seen: 0,
            cap: cap.max(1),
            rng: run_rng(0),
        }
    }

    /// Offers the next point of the stream.
    pub fn push(&mut self, p: Vec3) {
        if self.points.len() < self.cap {
            self.points.push(p);
        } else {
            let j = self.rng.random_range(0..=self.seen);
            if (j as usize) < self.cap {
                self.points[j as usize] = p;
            }
        }
        self.seen += 1;
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether no point was offered.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Points offered so far.
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// Whether some offered points were left out of the sample.
    pub fn is_partial(&self) -> bool {
        (self.points.len() as u64) < self.seen
    }

    /// δ of the whole stream (input units): the sample's δ, scaled down because the spacing of
    /// points on a surface grows as 1/√(share kept).
    pub fn delta(&self) -> f32 {
        let kept = self.points.len().max(1) as f64;
        let scale = (self.seen.max(1) as f64 / kept).sqrt();
        (delta(&self.points, &KdTree::new(&self.points)) as f64 / scale) as f32
    }
}

/// Neighbours searched for the tangential nearest neighbour: at 1.5δ of noise along the
/// normals the nearest point across the surface is usually the 3rd–10th nearest in space.
const TANGENTIAL_K: usize = 16;
/// Points sampled for [`tangential_delta`]: a median of this many is stable to well under 1%.
const TANGENTIAL_SAMPLES: usize = 20_000;

/// δ of the surface the points sample, robust to noise along the normals: the median over
/// (up to 20,000 evenly strided) points of the distance to the nearest neighbour measured in
/// the point's tangent plane. Noise inflates [`delta`] (by about 1.6× at 1.5δ along the
/// normals) but moves no point across the surface (input units).
pub fn tangential_delta(positions: &[Vec3], normals: &[Vec3], tree: &KdTree) -> f32 {
    if positions.len() < 2 || normals.len() != positions.len() {
        return delta(positions, tree);
    }
    let stride = positions.len().div_ceil(TANGENTIAL_SAMPLES);
    let mut d: Vec<f32> = (0..positions.len())
        .into_par_iter()
        .step_by(stride)
        .map(|i| {
            let (p, n) = (positions[i], normals[i]);
            tree.knn(p, TANGENTIAL_K + 1)
                .iter()
                .filter(|r| r.0 as usize != i)
                .map(|r| {
                    let v = positions[r.0 as usize] - p;
                    (v - n * n.dot(v)).length()
                })
                .fold(f32::INFINITY, f32::min)
        })
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return delta(positions, tree);
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// Per vertex of a graph of `n` vertices and `edges`, the label of its connected component
/// (the index of one of its vertices).
pub fn components(n: usize, edges: impl IntoIterator<Item = [u32; 2]>) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for [a, b] in edges {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent[ra as usize] = rb;
        }
    }
    (0..n as u32).map(|v| find(&mut parent, v)).collect()
}

/// Per point, the label of its cluster: points within `link` (input units) of each other are
/// in one cluster, and so, transitively, are their clusters.
pub fn clusters(positions: &[Vec3], link: f32) -> Vec<u32> {
    let tree = KdTree::new(positions);
    let edges: Vec<[u32; 2]> = positions
        .par_iter()
        .enumerate()
        .flat_map_iter(|(a, &p)| {
            tree.within(p, link)
                .into_iter()
                .filter(move |&b| (b as usize) > a)
                .map(move |b| [a as u32, b])
        })
        .collect();
    components(positions.len(), edges)
}

/// Indices of the first of `positions` in each axis-aligned cube of side `side` (input units),
/// in the order given: a thinning to about one point per cube.
pub fn first_per_cube(positions: impl Iterator<Item = Vec3>, side: f32) -> Vec<usize> {
    let mut seen = std::collections::HashSet::new();
    positions
        .enumerate()
        .filter(|(_, p)| seen.insert((*p / side).floor().as_ivec3().to_array()))
        .map(|(i, _)| i)
        .collect()
}

/// The points' indices in Morton (Z-curve) order of their positions: points near in space come
/// near in the order, so per-point work done in that order reads its neighbours from nearby
/// memory. Positions must be finite.
pub fn spatial_order(positions: &[Vec3]) -> Vec<u32> {
    let (lo, hi) = positions
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(*p), hi.max(*p))
        });
    let scale = ((1u32 << 21) - 1) as f32 / (hi - lo).max_element().max(f32::MIN_POSITIVE);
    // Spreads 21 bits to every third bit of a u64.
    let spread = |x: u32| {
        let mut x = u64::from(x) & 0x1f_ffff;
        x = (x | x << 32) & 0x1f_0000_0000_ffff;
        x = (x | x << 16) & 0x1f_0000_ff00_00ff;
        x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
        x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
        (x | x << 2) & 0x1249_2492_4924_9249
    };
    let mut keyed: Vec<(u64, u32)> = positions
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = ((*p - lo) * scale).as_uvec3();
            (spread(q.x) | spread(q.y) << 1 | spread(q.z) << 2, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_of_a_stream_estimates_the_whole_cloud_s_delta() {
        // 40,000 uniform random points on a unit square: the sample keeps 4,000.
        let mut rng = run_rng(7);
        let pts: Vec<Vec3> = (0..40_000)
            .map(|_| Vec3::new(rng.random(), rng.random(), 0.0))
            .collect();
        let whole = delta(&pts, &KdTree::new(&pts));
        let mut s = DeltaSample::new(4_000);
        pts.iter().for_each(|&p| s.push(p));
        assert_eq!(s.seen(), 40_000);
        assert!(s.is_partial());
        let est = s.delta();
        assert!((est / whole - 1.0).abs() < 0.05, "{est} against {whole}");
        // Seeded: the same stream gives the same estimate.
        let mut again = DeltaSample::new(4_000);
        pts.iter().for_each(|&p| again.push(p));
        assert_eq!(again.delta(), est);
        // A stream shorter than the sample is kept whole, and its δ is exact.
        let mut all = DeltaSample::new(100_000);
        pts.iter().for_each(|&p| all.push(p));
        assert!(!all.is_partial());
        assert_eq!(all.delta(), whole);
    }

    #[test]
    fn clusters_join_points_through_chains_of_near_neighbours_only() {
        // Two chains of points 0.4 apart along x, 3 apart in y, and a lone point.
        let mut pts: Vec<Vec3> = (0..10)
            .map(|k| Vec3::new(k as f32 * 0.4, 0.0, 0.0))
            .collect();
        pts.extend((0..10).map(|k| Vec3::new(k as f32 * 0.4, 3.0, 0.0)));
        pts.push(Vec3::new(10.0, 10.0, 10.0));
        let label = clusters(&pts, 0.5);
        assert!(label[..10].iter().all(|&l| l == label[0]));
        assert!(label[10..20].iter().all(|&l| l == label[10]));
        assert_ne!(label[0], label[10]);
        assert!(label[..20].iter().all(|&l| l != label[20]));
        // With a link longer than the gap, all but the lone point join.
        let label = clusters(&pts, 3.5);
        assert!(label[..20].iter().all(|&l| l == label[0]));
        assert_ne!(label[0], label[20]);
    }

    #[test]
    fn the_spatial_order_is_a_permutation_that_keeps_neighbours_close() {
        // A 32×32 grid listed in a scrambled order.
        let pts: Vec<Vec3> = (0..1024u32)
            .map(|i| {
                let k = (i * 389) % 1024;
                Vec3::new((k % 32) as f32, (k / 32) as f32, 0.0)
            })
            .collect();
        let order = spatial_order(&pts);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..1024).collect::<Vec<u32>>());
        let step = |o: &[u32]| {
            o.windows(2)
                .map(|w| pts[w[0] as usize].distance(pts[w[1] as usize]))
                .sum::<f32>()
                / (o.len() - 1) as f32
        };
        let given: Vec<u32> = (0..1024).collect();
        // Measured: 1.6 grid steps between consecutive points against 18 in the given order.
        assert!(
            step(&order) < 2.0 && step(&given) > 10.0,
            "{} {}",
            step(&order),
            step(&given)
        );
    }

    #[test]
    fn delta_of_a_regular_grid_is_its_spacing() {
        let pts: Vec<Vec3> = (0..400)
            .map(|i| Vec3::new((i % 20) as f32 * 0.5, (i / 20) as f32 * 0.5, 0.0))
            .collect();
        let t = KdTree::new(&pts);
        assert!((delta(&pts, &t) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn tangential_delta_of_a_noisy_plane_is_the_clean_spacing() {
        use rand::{Rng, SeedableRng};
        use rand_distr::Distribution;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let clean: Vec<Vec3> = (0..20_000)
            .map(|_| Vec3::new(rng.random::<f32>() * 50.0, rng.random::<f32>() * 50.0, 0.0))
            .collect();
        let d_clean = delta(&clean, &KdTree::new(&clean));
        // 1.5δ of noise along the plane's normal.
        let noise = rand_distr::Normal::new(0.0f32, 1.5 * d_clean).expect("σ > 0");
        let pts: Vec<Vec3> = clean
            .iter()
            .map(|&q| q + Vec3::Z * noise.sample(&mut rng))
            .collect();
        let t = KdTree::new(&pts);
        let normals = vec![Vec3::Z; pts.len()];
        let (plain, tangential) = (delta(&pts, &t), tangential_delta(&pts, &normals, &t));
        assert!(
            plain > 1.3 * d_clean,
            "noise inflates the plain δ: {plain} vs {d_clean}"
        );
        assert!(
            (tangential / d_clean - 1.0).abs() < 0.03,
            "tangential δ {tangential} vs {d_clean}"
        );
        // Without normals it is the plain δ.
        assert_eq!(tangential_delta(&pts, &[], &t), plain);
    }

    #[test]
    fn radius_query_matches_brute_force() {
        let pts: Vec<Vec3> = (0..1000)
            .map(|i| {
                let f = i as f32;
                Vec3::new(
                    (f * 0.618).fract(),
                    (f * 0.414).fract(),
                    (f * 0.732).fract(),
                )
            })
            .collect();
        let t = KdTree::new(&pts);
        let q = Vec3::splat(0.5);
        let mut got = t.within(q, 0.2);
        got.sort();
        let want: Vec<u32> = (0..1000)
            .filter(|&i| pts[i as usize].distance_squared(q) <= 0.04)
            .collect();
        assert_eq!(got, want);
        let k = t.knn(q, 5);
        assert_eq!(k.len(), 5);
        assert!(k.windows(2).all(|w| w[0].1 <= w[1].1));
    }

    #[test]
    fn block_queries_find_the_same_neighbours_as_plain_ones() {
        // A noisy sphere in Morton order (compact blocks), the same points in random order
        // (blocks wider than the radius, answered one by one), and two trees over one cloud:
        // the second tree must not reuse the first one's candidates.
        let mut rng = run_rng(3);
        let raw: Vec<Vec3> = (0..3000)
            .map(|_| {
                let v = Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
                v.normalize_or(Vec3::X) * (1.0 + 0.01 * rng.random::<f32>())
            })
            .collect();
        let order = spatial_order(&raw);
        let sorted: Vec<Vec3> = order.iter().map(|&i| raw[i as usize]).collect();
        for pts in [&sorted, &raw] {
            let (a, b) = (KdTree::new(pts), KdTree::new(pts));
            let mut s = BlockScratch::default();
            let (mut got, mut want) = (Vec::new(), Vec::new());
            for tree in [&a, &b] {
                for radius in [0.1, 0.3] {
                    for i in 0..pts.len() {
                        tree.within_of_point(pts, i, radius, &mut s, &mut got);
                        tree.within_into(pts[i], radius, &mut want);
                        got.sort_unstable();
                        want.sort_unstable();
                        assert_eq!(got, want, "point {i}, radius {radius}");
                    }
                }
            }
        }
    }

    #[test]
    fn thinning_keeps_one_point_per_cube() {
        let pts: Vec<Vec3> = (0..100)
            .map(|k| Vec3::new(0.005 + k as f32 * 0.01, 0.0, 0.0))
            .collect();
        let kept = first_per_cube(pts.iter().copied(), 0.1);
        assert_eq!(kept.len(), 10);
        assert_eq!(pts[kept[1]], Vec3::new(0.105, 0.0, 0.0));
    }
}
