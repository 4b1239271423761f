//! Point-to-primitive distances (input units).

use glam::Vec3;

/// Euclidean distance from `p` to the segment `ab` (a point when `a == b`).
pub fn point_segment(p: Vec3, a: Vec3, b: Vec3) -> f32 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(1e-30)).clamp(0.0, 1.0);
    p.distance(a + ab * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_is_to_the_nearest_point_of_the_segment_not_the_line() {
        let (a, b) = (Vec3::ZERO, Vec3::X);
        assert!((point_segment(Vec3::new(0.5, 2.0, 0.0), a, b) - 2.0).abs() < 1e-6);
        assert!((point_segment(Vec3::new(4.0, 0.0, 0.0), a, b) - 3.0).abs() < 1e-6);
        assert!((point_segment(Vec3::new(0.0, 0.0, -1.0), a, a) - 1.0).abs() < 1e-6);
    }
}
