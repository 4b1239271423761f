//! Distances to exact feature curves given as segments (training/cadgen's `.curves.ply`), with a
//! k-d tree over the segment midpoints so a query only visits the segments near it.

use glam::Vec3;

use crate::core::distance::point_segment;
use crate::core::spatial::KdTree;

/// Segments of the sharp curves and a tree over their midpoints.
pub struct CurveIndex {
    segs: Vec<(Vec3, Vec3)>,
    tree: Option<KdTree>,
    half: f32,
}

impl CurveIndex {
    /// Indexes the segments (input units).
    pub fn new(segs: Vec<(Vec3, Vec3)>) -> Self {
        let mids: Vec<Vec3> = segs.iter().map(|(a, b)| (*a + *b) * 0.5).collect();
        let half = segs
            .iter()
            .map(|(a, b)| a.distance(*b) * 0.5)
            .fold(0.0, f32::max);
        let tree = (!segs.is_empty()).then(|| KdTree::new(&mids));
        Self { segs, tree, half }
    }

    /// The segments (input units).
    pub fn segments(&self) -> &[(Vec3, Vec3)] {
        &self.segs
    }

    /// Total length of the curves (input units).
    pub fn length(&self) -> f32 {
        self.segs.iter().map(|(a, b)| a.distance(*b)).sum()
    }

    /// Distance from `p` to the nearest segment when it is at most `reach`, else infinity;
    /// `buf` is scratch space for the tree query.
    pub fn distance_within(&self, p: Vec3, reach: f32, buf: &mut Vec<u32>) -> f32 {
        let Some(tree) = &self.tree else {
            return f32::INFINITY;
        };
        tree.within_into(p, reach + self.half, buf);
        let d = buf
            .iter()
            .map(|&i| {
                let (a, b) = self.segs[i as usize];
                point_segment(p, a, b)
            })
            .fold(f32::INFINITY, f32::min);
        if d <= reach {
            d
        } else {
            f32::INFINITY
        }
    }

    /// Points along the curves every `step` or closer (each segment split evenly), with the
    /// curve length each one stands for.
    pub fn samples(&self, step: f32) -> Vec<(Vec3, f32)> {
        let mut out = Vec::new();
        for &(a, b) in &self.segs {
            let len = a.distance(b);
            let n = ((len / step).ceil() as usize).max(1);
            for k in 0..n {
                let t = (k as f32 + 0.5) / n as f32;
                out.push((a.lerp(b, t), len / n as f32));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_to_a_square_outline() {
        let c = [
            Vec3::ZERO,
            Vec3::X,
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::Y,
            Vec3::ZERO,
        ];
        let idx = CurveIndex::new(c.windows(2).map(|w| (w[0], w[1])).collect());
        let mut buf = Vec::new();
        let d = idx.distance_within(Vec3::new(0.5, 0.5, 0.3), 2.0, &mut buf);
        assert!((d - (0.25f32 + 0.09).sqrt()).abs() < 1e-6, "{d}");
        assert_eq!(
            idx.distance_within(Vec3::new(0.5, 0.5, 3.0), 1.0, &mut buf),
            f32::INFINITY
        );
        assert!((idx.length() - 4.0).abs() < 1e-6);
        let s = idx.samples(0.3);
        assert_eq!(s.len(), 16);
        assert!((s.iter().map(|x| x.1).sum::<f32>() - 4.0).abs() < 1e-5);
        let empty = CurveIndex::new(Vec::new());
        assert_eq!(
            empty.distance_within(Vec3::ZERO, 1.0, &mut buf),
            f32::INFINITY
        );
    }
}
