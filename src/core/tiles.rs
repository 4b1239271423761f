//! Spatial tiles of a cloud too large to hold: boxes of at most a given number of points,
//! planned from point counts on a coarse grid, each with a halo of neighbours around it.

use glam::Vec3;

/// Cells per axis of the counting grid (64³ counters, 1 MiB).
pub const GRID: usize = 64;

/// Point counts on a regular grid over a cloud's bounding box.
#[derive(Debug, Clone)]
pub struct CountGrid {
    lo: Vec3,
    cell: Vec3,
    counts: Vec<u32>,
}

impl CountGrid {
    /// An empty grid of [`GRID`]³ cells over the box `lo`..`hi` (input units).
    pub fn new(lo: Vec3, hi: Vec3) -> Self {
        // A flat or degenerate box still gets cells of positive size.
        let span = (hi - lo).max(Vec3::splat(f32::MIN_POSITIVE)) * (1.0 + 1e-6);
        Self {
            lo,
            cell: span / GRID as f32,
            counts: vec![0; GRID * GRID * GRID],
        }
    }

    /// The cell of `p` (clamped into the grid).
    pub fn cell_of(&self, p: Vec3) -> usize {
        let c = ((p - self.lo) / self.cell).floor();
        let at = |v: f32| (v.max(0.0) as usize).min(GRID - 1);
        (at(c.z) * GRID + at(c.y)) * GRID + at(c.x)
    }

    /// Counts `p`.
    pub fn add(&mut self, p: Vec3) {
        let c = self.cell_of(p);
        self.counts[c] = self.counts[c].saturating_add(1);
    }

    fn count(&self, lo: [usize; 3], hi: [usize; 3]) -> u64 {
        let mut n = 0u64;
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                let row = (z * GRID + y) * GRID;
                n += self.counts[row + lo[0]..row + hi[0]]
                    .iter()
                    .map(|&c| c as u64)
                    .sum::<u64>();
            }
        }
        n
    }
}

/// The tiles of a cloud: boxes of whole grid cells and the tile of every cell.
#[derive(Debug, Clone)]
pub struct Tiles {
    grid: CountGrid,
    /// Each tile's box, world units (input units), without its halo.
    pub boxes: Vec<(Vec3, Vec3)>,
    /// Points counted in each tile.
    pub counts: Vec<u64>,
    owner: Vec<u32>,
}

impl Tiles {
    /// Splits the grid's points into tiles of at most `max` points (a single cell may hold
    /// more): each box is halved across its longest side at the count's median, until small
    /// enough. Empty boxes are dropped.
    pub fn plan(grid: CountGrid, max: u64) -> Self {
        let mut leaves = Vec::new();
        let mut todo = vec![([0usize; 3], [GRID; 3])];
        while let Some((lo, hi)) = todo.pop() {
            let n = grid.count(lo, hi);
            if n == 0 {
                continue;
            }
            let ext = [0, 1, 2].map(|a| (hi[a] - lo[a]) as f32 * grid.cell[a]);
            let axis = (0..3)
                .filter(|&a| hi[a] - lo[a] > 1)
                .max_by(|&a, &b| ext[a].total_cmp(&ext[b]));
            let Some(axis) = axis.filter(|_| n > max) else {
                leaves.push((lo, hi, n));
                continue;
            };
            // The first cut whose lower part holds at least half the points, kept inside.
            let mut cut = lo[axis] + 1;
            let mut below = 0u64;
            for c in lo[axis]..hi[axis] - 1 {
                let (mut a, mut b) = (lo, hi);
                a[axis] = c;
                b[axis] = c + 1;
                below += grid.count(a, b);
                cut = c + 1;
                if 2 * below >= n {
                    break;
                }
            }
            let (mut left_hi, mut right_lo) = (hi, lo);
            left_hi[axis] = cut;
            right_lo[axis] = cut;
            todo.push((right_lo, hi));
            todo.push((lo, left_hi));
        }
        leaves.sort_by_key(|(lo, _, _)| (lo[2], lo[1], lo[0]));
        let mut owner = vec![u32::MAX; GRID * GRID * GRID];
        let mut boxes = Vec::with_capacity(leaves.len());
        let mut counts = Vec::with_capacity(leaves.len());
        for (t, (lo, hi, n)) in leaves.iter().enumerate() {
            for z in lo[2]..hi[2] {
                for y in lo[1]..hi[1] {
                    let row = (z * GRID + y) * GRID;
                    owner[row + lo[0]..row + hi[0]].fill(t as u32);
                }
            }
            let corner = |c: [usize; 3]| {
                grid.lo + Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) * grid.cell
            };
            boxes.push((corner(*lo), corner(*hi)));
            counts.push(*n);
        }
        Self {
            grid,
            boxes,
            counts,
            owner,
        }
    }

    /// The tile that owns `p` (every counted point has one).
    pub fn owner(&self, p: Vec3) -> usize {
        let t = self.owner[self.grid.cell_of(p)];
        // A point outside every counted cell (not counted) goes to the first tile.
        if t == u32::MAX {
            0
        } else {
            t as usize
        }
    }

    /// Calls `f` with every tile whose box grown by `halo` holds `p`, the owner included.
    pub fn near(&self, p: Vec3, halo: f32, mut f: impl FnMut(usize)) {
        let own = self.owner(p);
        for (t, (lo, hi)) in self.boxes.iter().enumerate() {
            if t == own || (p.cmpge(*lo - halo).all() && p.cmple(*hi + halo).all()) {
                f(t);
            }
        }
    }

    /// The distance from `p` to the outside of tile `t`'s box grown by `halo` (0 outside it).
    pub fn depth(&self, t: usize, p: Vec3, halo: f32) -> f32 {
        let (lo, hi) = self.boxes[t];
        let d = (p - (lo - halo)).min((hi + halo) - p);
        d.min_element().max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sampling::sample_uniform;
    use crate::core::shapes;

    #[test]
    fn tiles_hold_at_most_the_limit_and_every_point_has_exactly_one_owner() {
        let c = sample_uniform(&shapes::icosphere(1.0, 3), 20_000, 3);
        let (lo, hi) = c.positions.iter().fold(
            (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        );
        let mut g = CountGrid::new(lo, hi);
        c.positions.iter().for_each(|p| g.add(*p));
        let t = Tiles::plan(g, 3_000);
        assert!(t.boxes.len() >= 7, "{} tiles", t.boxes.len());
        assert!(t.counts.iter().all(|&n| n <= 3_000), "{:?}", t.counts);
        assert_eq!(t.counts.iter().sum::<u64>(), 20_000);
        let mut owned = vec![0u64; t.boxes.len()];
        for p in &c.positions {
            let o = t.owner(*p);
            owned[o] += 1;
            let (a, b) = t.boxes[o];
            assert!(p.cmpge(a - 1e-5).all() && p.cmple(b + 1e-5).all());
            let mut mine = 0;
            t.near(*p, 0.0, |u| mine += (u == o) as usize);
            assert_eq!(mine, 1);
        }
        assert_eq!(owned, t.counts);
    }

    #[test]
    fn a_halo_reaches_exactly_the_points_near_a_box() {
        let c = sample_uniform(&shapes::icosphere(1.0, 3), 5_000, 4);
        let mut g = CountGrid::new(Vec3::splat(-1.0), Vec3::splat(1.0));
        c.positions.iter().for_each(|p| g.add(*p));
        let t = Tiles::plan(g, 1_000);
        let halo = 0.2;
        for p in &c.positions {
            let mut got = Vec::new();
            t.near(*p, halo, |u| got.push(u));
            for (u, (lo, hi)) in t.boxes.iter().enumerate() {
                let gap = (*lo - *p).max(*p - *hi).max(Vec3::ZERO).max_element();
                if gap < halo * 0.99 {
                    assert!(got.contains(&u), "tile {u} at gap {gap}");
                }
                if gap > halo * 1.01 {
                    assert!(!got.contains(&u), "tile {u} at gap {gap}");
                }
            }
        }
    }
}
