//! The baseline without learning: PCA surface variation λ0/(λ0+λ1+λ2) of the neighbours within
//! a radius, scaled by 3 (its largest value) and clamped to [0, 1].

use glam::Vec3;
use rayon::prelude::*;

use crate::core::normals;
use crate::core::spatial::KdTree;

/// Surface variation of every point within `radius` (input units), scaled to [0, 1].
pub fn compute(positions: &[Vec3], tree: &KdTree, radius: f32) -> Vec<f32> {
    positions
        .par_iter()
        .map_init(Vec::new, |nb, p| {
            tree.within_into(*p, radius, nb);
            if nb.len() < 4 {
                return 0.0;
            }
            let (_, cov, _) = normals::covariance(nb.iter().map(|&i| positions[i as usize]));
            let (l, _) = normals::sym_eigen(cov);
            let sum = (l[0] + l[1] + l[2]).max(1e-30);
            (3.0 * l[0] / sum).clamp(0.0, 1.0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_has_no_variation_and_a_crease_has_some() {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.1 - 2.0, j as f32 * 0.1 - 2.0);
                pts.push(Vec3::new(x, y, 0.0));
                // A 90° crease along x = 2.
                pts.push(Vec3::new(2.0, y, x + 2.05));
            }
        }
        let tree = KdTree::new(&pts);
        let v = compute(&pts, &tree, 0.5);
        let far = pts.iter().position(|p| p.x < -1.0 && p.z == 0.0).unwrap();
        let edge = pts
            .iter()
            .position(|p| (p.x - 1.9).abs() < 1e-4 && p.z == 0.0)
            .unwrap();
        assert!(v[far] < 1e-4, "{}", v[far]);
        assert!(v[edge] > 0.1, "{}", v[edge]);
    }
}
