//! Neighbourhood representations fed to the sharpness models: Cartesian heightmaps (§3.2.2),
//! normal angles on a radial grid (§3.1.4) and radial-grid heightmaps (§3.2.1). One contract
//! serves dataset writing and inference, so a model always sees what it was trained on.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::core::mls::{self, Surface};
use crate::core::spatial::KdTree;
use crate::local::grid::{self, GridParams, RadialGrid};
use crate::local::heightmap::{self, Frame, HeightmapParams, MAX_NEIGHBOURS_SHARPNESS};

/// Default side of a radial-grid representation: 30 rings × 30 spokes (§3.1.4).
pub const RADIAL_SIZE: usize = 30;

/// Which representation, as named in a model's contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// Cartesian k×k heightmap: height/r + 1 splatted with σ = 5r/k, 0 where empty.
    #[default]
    Heightmap,
    /// Unsigned angle (radians) between each radial-grid normal and the centre normal.
    NormalAngles,
    /// Signed height of each radial-grid point above the centre's tangent plane, over R.
    RadialHeightmap,
}

/// A representation with its size: k×k pixels, or k rings × k spokes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Spec {
    /// Representation.
    pub kind: Kind,
    /// Side k.
    pub size: usize,
    /// Normal angles only: each ring sorted ascending (rotation invariant, §3.1.4).
    pub sorted: bool,
}

impl Spec {
    /// `kind` at its default size (64 for heightmaps, 30 for radial grids), unsorted.
    pub fn new(kind: Kind) -> Self {
        let size = match kind {
            Kind::Heightmap => heightmap::DEFAULT_SIZE,
            Kind::NormalAngles | Kind::RadialHeightmap => RADIAL_SIZE,
        };
        Self {
            kind,
            size,
            sorted: false,
        }
    }

    /// Contract name: `heightmap`, `normal-angles` or `radial-heightmap`.
    pub fn name(&self) -> &'static str {
        match self.kind {
            Kind::Heightmap => "heightmap",
            Kind::NormalAngles => "normal-angles",
            Kind::RadialHeightmap => "radial-heightmap",
        }
    }

    /// Values per row (k·k).
    pub fn len(&self) -> usize {
        self.size * self.size
    }

    /// True when a row holds no values.
    pub fn is_empty(&self) -> bool {
        self.size == 0
    }

    /// The contract written to a dataset's meta.json and a model's manifest entry.
    pub fn contract(&self) -> serde_json::Value {
        let common = serde_json::json!({
            "name": self.name(),
            "size": self.size,
            "radius_unit": "delta of the input cloud (median nearest-neighbour distance)",
            "normals": "oriented PCA, k = 30",
            "ground_truth": "max(0, 1 - d / (4 delta_clean))",
        });
        let extra = match self.kind {
            Kind::Heightmap => serde_json::json!({
                "sigma": "5 r / k",
                "max_neighbours": MAX_NEIGHBOURS_SHARPNESS,
                "offset": 1.0,
                "empty": 0.0,
                "normals": "oriented PCA, k = 30, back-facing neighbours culled",
                "tangent_frame": "glam any_orthonormal_pair rotated by a random angle (training) / 0 (inference)",
            }),
            Kind::NormalAngles | Kind::RadialHeightmap => serde_json::json!({
                "layout": "row = ring (inner first), column = spoke; rings at (i + 0.5 for i = 0, else i + 1) R / k along the surface",
                "grid": "Algorithm 2 on the MLS proxy surface, r = 3 delta",
                "value": if self.kind == Kind::NormalAngles {
                    "unsigned angle to the centre normal, radians"
                } else {
                    "signed height above the centre's tangent plane / R"
                },
                "sorted": self.sorted,
                "tangent_frame": "spoke 0 along glam any_orthonormal_pair of the projected centre normal, rotated by a random angle (training) / 0 (inference)",
            }),
        };
        let mut v = common;
        if let (Some(a), serde_json::Value::Object(b)) = (v.as_object_mut(), extra) {
            a.extend(b);
        }
        v
    }

    /// Reads a model's contract; models older than the field are heightmaps.
    pub fn from_contract(v: &serde_json::Value) -> Result<Self, String> {
        let kind = match v
            .get("name")
            .and_then(|n| n.as_str())
            .unwrap_or("heightmap")
        {
            "heightmap" => Kind::Heightmap,
            "normal-angles" => Kind::NormalAngles,
            "radial-heightmap" => Kind::RadialHeightmap,
            other => {
                return Err(format!(
                    "representation {other:?} is not one this build knows \
                     (heightmap, normal-angles, radial-heightmap); update crease"
                ))
            }
        };
        let mut s = Self::new(kind);
        if let Some(k) = v.get("size").and_then(|k| k.as_u64()) {
            if !(4..=256).contains(&k) {
                return Err(format!("representation size {k}; expected 4 to 256"));
            }
            s.size = k as usize;
        }
        s.sorted = v.get("sorted").and_then(|b| b.as_bool()).unwrap_or(false);
        Ok(s)
    }
}

/// What every row of one cloud reads: noisy positions, their PCA normals, tree and δ.
pub struct Cloud<'a> {
    /// Positions.
    pub positions: &'a [Vec3],
    /// Oriented normals.
    pub normals: &'a [Vec3],
    /// Tree over `positions`.
    pub tree: &'a KdTree,
    /// δ of `positions` (input units).
    pub delta: f32,
}

impl<'a> Cloud<'a> {
    /// The MLS proxy surface (r = 3δ) the radial grids unfold on.
    pub fn surface(&self) -> Surface<'a> {
        Surface::new(
            self.positions,
            self.normals,
            self.tree,
            mls::DEFAULT_RADIUS * self.delta,
        )
    }
}

/// Per-thread buffers.
pub struct Scratch {
    hm: heightmap::Scratch,
    mls: mls::Scratch,
    grid: RadialGrid,
}

impl Default for Scratch {
    fn default() -> Self {
        Self {
            hm: heightmap::Scratch::default(),
            mls: grid::spoke_scratch(),
            grid: RadialGrid::default(),
        }
    }
}

/// One row for point `i`: radius in δ, tangent frame rotated by `angle`, heightmap subsets
/// seeded by `seed`; the radial-grid kinds unfold on `surface`. Writes `spec.len()` values.
#[allow(clippy::too_many_arguments)]
pub fn build_into(
    spec: &Spec,
    c: &Cloud,
    surface: &Surface,
    i: usize,
    radius: f32,
    angle: f32,
    seed: u64,
    s: &mut Scratch,
    out: &mut [f32],
) {
    let r = radius * c.delta;
    let (p, n) = (c.positions[i], c.normals[i]);
    if spec.kind == Kind::Heightmap {
        let params = HeightmapParams {
            size: spec.size,
            radius: r,
            max_neighbours: MAX_NEIGHBOURS_SHARPNESS,
            seed,
        };
        let f = Frame::new(p, n, angle);
        heightmap::sparse_into(
            c.positions,
            Some(c.normals),
            c.tree,
            i,
            &f,
            &params,
            &mut s.hm,
            out,
        );
        return;
    }
    let params = GridParams {
        radius: r,
        rings: spec.size,
        spokes: spec.size,
        angle,
    };
    grid::unfold_into(surface, p, n, &params, &mut s.mls, &mut s.grid);
    let g = &s.grid;
    if spec.kind == Kind::NormalAngles {
        for (o, a) in out.iter_mut().zip(g.normal_angles()) {
            *o = a;
        }
        if spec.sorted {
            for ring in out.chunks_mut(spec.size) {
                ring.sort_unstable_by(f32::total_cmp);
            }
        }
    } else {
        for (o, h) in out.iter_mut().zip(g.heights()) {
            *o = h / r;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::spatial::delta;

    fn plane_and_fold() -> (Vec<Vec3>, Vec<Vec3>) {
        // Two half-planes meeting at x = 0 at 90°: z = 0 for x < 0, z = x for x ≥ 0 (45° up).
        let h = 0.05;
        let (mut p, mut n) = (Vec::new(), Vec::new());
        for a in -40..40 {
            for b in -40..40 {
                let (x, y) = (a as f32 * h, b as f32 * h);
                if x < 0.0 {
                    p.push(Vec3::new(x, y, 0.0));
                    n.push(Vec3::Z);
                } else {
                    p.push(Vec3::new(x, y, x));
                    n.push(Vec3::new(-1.0, 0.0, 1.0).normalize());
                }
            }
        }
        (p, n)
    }

    fn row(spec: Spec, i: usize, angle: f32) -> Vec<f32> {
        let (p, n) = plane_and_fold();
        let tree = KdTree::new(&p);
        let c = Cloud {
            positions: &p,
            normals: &n,
            tree: &tree,
            delta: delta(&p, &tree),
        };
        let surface = c.surface();
        let mut out = vec![0.0; spec.len()];
        build_into(
            &spec,
            &c,
            &surface,
            i,
            8.0,
            angle,
            0,
            &mut Scratch::default(),
            &mut out,
        );
        out
    }

    fn index_near(x: f32) -> usize {
        let (p, _) = plane_and_fold();
        (0..p.len())
            .min_by(|a, b| {
                let d = |i: usize| (p[i].x - x).abs() + p[i].y.abs();
                d(*a).total_cmp(&d(*b))
            })
            .unwrap()
    }

    #[test]
    fn normal_angles_are_zero_on_a_plane_and_reach_the_fold_angle_across_an_edge() {
        let far = row(Spec::new(Kind::NormalAngles), index_near(-1.5), 0.0);
        assert!(far.iter().all(|a| a.abs() < 1e-3), "plane: {:?}", &far[..5]);
        let spec = Spec {
            sorted: true,
            ..Spec::new(Kind::NormalAngles)
        };
        let near = row(spec, index_near(-0.2), 0.0);
        // The outer ring crosses the fold: its largest angle is close to 45°, its smallest 0.
        let outer = &near[near.len() - spec.size..];
        let (lo, hi) = (outer[0], outer[spec.size - 1]);
        assert!(lo < 0.05, "{lo}");
        assert!(
            (hi - std::f32::consts::FRAC_PI_4).abs() < 0.1,
            "{hi} rad, expected about 0.785"
        );
        assert!(outer.windows(2).all(|w| w[0] <= w[1]), "sorted rings");
    }

    #[test]
    fn sorted_angles_do_not_change_with_the_tangent_frame() {
        let spec = Spec {
            sorted: true,
            ..Spec::new(Kind::NormalAngles)
        };
        let i = index_near(-0.2);
        let (a, b) = (row(spec, i, 0.0), row(spec, i, 1.0));
        // Rotating the frame moves spokes, so sorted rings agree up to the sampling of the spokes.
        let diff = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(diff < 0.2, "max diff {diff}");
    }

    #[test]
    fn radial_heightmap_is_flat_on_a_plane_and_rises_over_the_fold() {
        let far = row(Spec::new(Kind::RadialHeightmap), index_near(-1.5), 0.0);
        assert!(far.iter().all(|h| h.abs() < 1e-3));
        let near = row(Spec::new(Kind::RadialHeightmap), index_near(-0.2), 0.0);
        let max = near.iter().copied().fold(f32::MIN, f32::max);
        let min = near.iter().copied().fold(f32::MAX, f32::min);
        assert!(max > 0.3 && min > -0.05, "max {max}, min {min}");
    }

    #[test]
    fn contracts_round_trip_and_unknown_names_are_refused() {
        for kind in [Kind::Heightmap, Kind::NormalAngles, Kind::RadialHeightmap] {
            let s = Spec {
                sorted: kind == Kind::NormalAngles,
                ..Spec::new(kind)
            };
            assert_eq!(Spec::from_contract(&s.contract()), Ok(s));
        }
        let e = Spec::from_contract(&serde_json::json!({"name": "voxels"})).unwrap_err();
        assert!(e.contains("voxels") && e.contains("update crease"), "{e}");
        // Manifests written before the field existed describe heightmaps.
        let old = serde_json::json!({"size": 64, "sigma": "5 r / k"});
        assert_eq!(Spec::from_contract(&old).unwrap().kind, Kind::Heightmap);
    }
}
