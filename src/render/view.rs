//! Orthographic views: where the camera looks from (z is up, as in LAS and most CAD).

use glam::Vec3;

/// A named viewing direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[cfg_attr(feature = "service", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum View {
    /// From above-front-right: azimuth −45°, elevation 35.26° (the isometric angle).
    #[default]
    Iso,
    /// From −y, looking along +y.
    Front,
    /// From +y.
    Back,
    /// From −x.
    Left,
    /// From +x.
    Right,
    /// From +z, looking down.
    Top,
    /// From −z, looking up.
    Bottom,
}

impl View {
    /// The camera basis `(right, up, toward the viewer)`, orthonormal.
    pub fn basis(self) -> (Vec3, Vec3, Vec3) {
        let back = match self {
            View::Iso => Vec3::new(1.0, -1.0, 1.0).normalize(),
            View::Front => -Vec3::Y,
            View::Back => Vec3::Y,
            View::Left => -Vec3::X,
            View::Right => Vec3::X,
            View::Top => Vec3::Z,
            View::Bottom => -Vec3::Z,
        };
        // Up is world z, except when looking along z, where it is world y.
        let world_up = if back.z.abs() > 0.99 {
            Vec3::Y
        } else {
            Vec3::Z
        };
        let right = world_up.cross(back).normalize();
        let up = back.cross(right);
        (right, up, back)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_basis_is_right_handed_and_orthonormal() {
        for v in [
            View::Iso,
            View::Front,
            View::Back,
            View::Left,
            View::Right,
            View::Top,
            View::Bottom,
        ] {
            let (r, u, b) = v.basis();
            assert!((r.cross(u) - b).length() < 1e-5, "{v:?}");
            assert!(r.dot(u).abs() < 1e-6 && r.dot(b).abs() < 1e-6);
        }
        // Front: x to the right, z up.
        let (r, u, _) = View::Front.basis();
        assert!((r - Vec3::X).length() < 1e-6 && (u - Vec3::Z).length() < 1e-6);
    }
}
