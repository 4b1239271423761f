//! Training and evaluation shapes of thesis §3.1.3.1, Fig. 12 and §4.2.4.1, sampled exactly on
//! their analytic surfaces, with exact ground-truth sharpness s = max(0, 1 − d/(4δ)), d being
//! the distance to the nearest analytic sharp feature curve and δ that of the clean samples.
//! Mesh ground truth (`crease sample --sharpness-gt`) uses the edges whose dihedral angle
//! exceeds 30°.

use std::collections::HashMap;

use glam::Vec3;
use rand::Rng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::core::cloud::{AttrData, PointCloud};
use crate::core::mesh::TriMesh;
use crate::core::sampling::{poisson_select, subset, SampleMethod};
use crate::core::seed::run_rng;
use crate::core::spatial::{delta, KdTree};
use crate::data::curves::CurveIndex;

/// Sharpness tapers to 0 at this distance from a feature, in δ.
pub const TAPER: f32 = 4.0;
/// Mesh edges sharper than this dihedral angle (degrees) are features.
pub const DIHEDRAL_DEGREES: f32 = 30.0;

/// A shape `crease synth` can generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Shape {
    /// Unit sphere (no features).
    Sphere,
    /// Closed cylinder: two rim circles.
    Cylinder,
    /// Cone standing on a square sheet: base circle (concave) and apex.
    Cone,
    /// Icosahedron: 30 edges and 12 corners.
    Icosahedron,
    /// Union of four cubes: convex and concave edges and corners.
    Cubes,
    /// Convex crease between two concave-up curved sheets.
    #[cfg_attr(feature = "cli", value(name = "wedge-1"))]
    Wedge1,
    /// Crease between a concave and a convex sheet.
    #[cfg_attr(feature = "cli", value(name = "wedge-2"))]
    Wedge2,
    /// Concave crease (valley) between sheets of different curvature.
    #[cfg_attr(feature = "cli", value(name = "wedge-3"))]
    Wedge3,
    /// Evaluation only: a circular-arc groove swept along a larger arc (§4.2.4.1).
    #[cfg_attr(feature = "cli", value(name = "half-pipe"))]
    HalfPipe,
}

/// An analytic sharp feature.
#[derive(Debug, Clone, Copy)]
pub enum Feature {
    /// A straight edge.
    Segment(Vec3, Vec3),
    /// An arc of the circle of radius `r` around the z axis at height `z`, φ ∈ [φ0, φ1].
    Arc {
        /// Circle radius.
        r: f32,
        /// Height of the circle.
        z: f32,
        /// Start angle, radians.
        phi0: f32,
        /// End angle, radians.
        phi1: f32,
    },
    /// A corner or apex.
    Point(Vec3),
}

impl Feature {
    /// Euclidean distance from `p` to the feature.
    pub fn distance(&self, p: Vec3) -> f32 {
        match *self {
            Feature::Segment(a, b) => crate::core::distance::point_segment(p, a, b),
            Feature::Point(q) => p.distance(q),
            Feature::Arc { r, z, phi0, phi1 } => {
                let phi = p.y.atan2(p.x);
                let full = phi1 - phi0 >= std::f32::consts::TAU - 1e-6;
                let at = |f: f32| Vec3::new(r * f.cos(), r * f.sin(), z);
                if full || (phi0..=phi1).contains(&phi) {
                    let rho = (p.x * p.x + p.y * p.y).sqrt();
                    ((rho - r).powi(2) + (p.z - z).powi(2)).sqrt()
                } else {
                    p.distance(at(phi0)).min(p.distance(at(phi1)))
                }
            }
        }
    }
}

/// A surface piece that can be sampled area-uniformly with exact normals.
enum Patch {
    Triangle([Vec3; 3]),
    /// Square with corner `o`, edges `u`, `v` and outward normal `n`.
    Square {
        o: Vec3,
        u: Vec3,
        v: Vec3,
        n: Vec3,
    },
    Sphere {
        r: f32,
    },
    /// Cylinder side around z, radius r, z ∈ [z0, z1].
    Tube {
        r: f32,
        z0: f32,
        z1: f32,
    },
    /// Disk at height z, radius r, normal ±z.
    Disk {
        r: f32,
        z: f32,
        up: bool,
    },
    /// Cone side from the base circle (radius r at z = 0) to the apex at height h.
    ConeSide {
        r: f32,
        h: f32,
    },
    /// The square [-1,1]² at z = 0 minus the disk of radius r.
    SheetWithHole {
        r: f32,
    },
    /// Height field z = f(x) over [-1,1]².
    Profile {
        f: fn(f32) -> (f32, f32),
    },
    /// Surface of revolution z = g(ρ), ρ ∈ [ρ0, ρ1], φ ∈ [φ0, φ1].
    Revolution {
        g: fn(f32) -> (f32, f32),
        rho0: f32,
        rho1: f32,
        phi0: f32,
        phi1: f32,
    },
}

/// Upper bound of sqrt(1 + f'²) used for rejection sampling of height fields.
const SLOPE_BOUND: f32 = 3.0;

impl Patch {
    fn area(&self) -> f64 {
        use std::f64::consts::PI;
        match *self {
            Patch::Triangle([a, b, c]) => 0.5 * (b - a).cross(c - a).length() as f64,
            Patch::Square { u, v, .. } => u.cross(v).length() as f64,
            Patch::Sphere { r } => 4.0 * PI * (r as f64).powi(2),
            Patch::Tube { r, z0, z1 } => 2.0 * PI * r as f64 * (z1 - z0) as f64,
            Patch::Disk { r, .. } => PI * (r as f64).powi(2),
            Patch::ConeSide { r, h } => PI * r as f64 * ((r * r + h * h) as f64).sqrt(),
            Patch::SheetWithHole { r } => 4.0 - PI * (r as f64).powi(2),
            Patch::Profile { f } => integrate(|x| (1.0 + f(x).1.powi(2)).sqrt() * 2.0, -1.0, 1.0),
            Patch::Revolution {
                g,
                rho0,
                rho1,
                phi0,
                phi1,
            } => {
                (phi1 - phi0) as f64
                    * integrate(|rho| rho * (1.0 + g(rho).1.powi(2)).sqrt(), rho0, rho1)
            }
        }
    }

    fn sample(&self, rng: &mut Pcg64Mcg) -> (Vec3, Vec3) {
        let tau = std::f32::consts::TAU;
        match *self {
            Patch::Triangle([a, b, c]) => {
                let (r1, r2) = (rng.random::<f32>().sqrt(), rng.random::<f32>());
                (
                    a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2),
                    (b - a).cross(c - a).normalize(),
                )
            }
            Patch::Square { o, u, v, n } => {
                (o + u * rng.random::<f32>() + v * rng.random::<f32>(), n)
            }
            Patch::Sphere { r } => {
                let z = 2.0 * rng.random::<f32>() - 1.0;
                let phi = tau * rng.random::<f32>();
                let s = (1.0 - z * z).max(0.0).sqrt();
                let n = Vec3::new(s * phi.cos(), s * phi.sin(), z);
                (n * r, n)
            }
            Patch::Tube { r, z0, z1 } => {
                let phi = tau * rng.random::<f32>();
                let n = Vec3::new(phi.cos(), phi.sin(), 0.0);
                (n * r + Vec3::Z * (z0 + (z1 - z0) * rng.random::<f32>()), n)
            }
            Patch::Disk { r, z, up } => {
                let (rho, phi) = (r * rng.random::<f32>().sqrt(), tau * rng.random::<f32>());
                (
                    Vec3::new(rho * phi.cos(), rho * phi.sin(), z),
                    if up { Vec3::Z } else { -Vec3::Z },
                )
            }
            Patch::ConeSide { r, h } => {
                // Distance from the apex grows as sqrt(u) for an area-uniform sample.
                let t = rng.random::<f32>().sqrt();
                let phi = tau * rng.random::<f32>();
                let (c, s) = (phi.cos(), phi.sin());
                let p = Vec3::new(r * t * c, r * t * s, h * (1.0 - t));
                (p, Vec3::new(h * c, h * s, r).normalize())
            }
            Patch::SheetWithHole { r } => loop {
                let (x, y) = (
                    2.0 * rng.random::<f32>() - 1.0,
                    2.0 * rng.random::<f32>() - 1.0,
                );
                if x * x + y * y >= r * r {
                    return (Vec3::new(x, y, 0.0), Vec3::Z);
                }
            },
            Patch::Profile { f } => loop {
                let (x, y) = (
                    2.0 * rng.random::<f32>() - 1.0,
                    2.0 * rng.random::<f32>() - 1.0,
                );
                let (z, d) = f(x);
                let stretch = (1.0 + d * d).sqrt();
                if rng.random::<f32>() * SLOPE_BOUND <= stretch {
                    return (Vec3::new(x, y, z), Vec3::new(-d, 0.0, 1.0).normalize());
                }
            },
            Patch::Revolution {
                g,
                rho0,
                rho1,
                phi0,
                phi1,
            } => loop {
                let rho = (rng.random::<f32>() * (rho1 * rho1 - rho0 * rho0) + rho0 * rho0).sqrt();
                let phi = phi0 + (phi1 - phi0) * rng.random::<f32>();
                let (z, d) = g(rho);
                if rng.random::<f32>() * SLOPE_BOUND <= (1.0 + d * d).sqrt() {
                    let (c, s) = (phi.cos(), phi.sin());
                    return (
                        Vec3::new(rho * c, rho * s, z),
                        Vec3::new(-d * c, -d * s, 1.0).normalize(),
                    );
                }
            },
        }
    }
}

fn integrate(f: impl Fn(f32) -> f32, a: f32, b: f32) -> f64 {
    let n = 4096;
    let h = (b - a) / n as f32;
    (0..n)
        .map(|i| f(a + h * (i as f32 + 0.5)) as f64)
        .sum::<f64>()
        * h as f64
}

fn wedge1(x: f32) -> (f32, f32) {
    (-0.6 * x.abs() + 0.3 * x * x, -0.6 * x.signum() + 0.6 * x)
}
fn wedge2(x: f32) -> (f32, f32) {
    if x < 0.0 {
        (0.5 * x + 0.4 * x * x, 0.5 + 0.8 * x)
    } else {
        (-0.5 * x - 0.4 * x * x, -0.5 - 0.8 * x)
    }
}
fn wedge3(x: f32) -> (f32, f32) {
    if x < 0.0 {
        (-0.8 * x - 0.3 * x * x, -0.8 - 0.6 * x)
    } else {
        (0.4 * x + 0.5 * x * x, 0.4 + x)
    }
}

/// Half-pipe groove: centre radius 0.6, half-width 0.2, arc radius 0.25 (depth 0.1).
const PIPE: (f32, f32, f32) = (0.6, 0.2, 0.25);
fn half_pipe(rho: f32) -> (f32, f32) {
    let (c, w, a) = PIPE;
    let u = rho - c;
    if u.abs() >= w {
        return (0.0, 0.0);
    }
    let s = (a * a - u * u).sqrt();
    (-(s - (a * a - w * w).sqrt()), u / s)
}

fn icosahedron() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let m = crate::core::shapes::icosphere(1.0, 0);
    (m.vertices, m.faces)
}

/// Voxel polycube of four overlapping cubes, voxel size 0.25, centred in [-1,1]³.
fn cube_voxels() -> Vec<[i32; 3]> {
    let boxes = [
        ([0, 0, 0], [4, 4, 4]),
        ([2, 2, 2], [6, 6, 6]),
        ([4, 0, 0], [8, 3, 3]),
        ([1, 4, 0], [4, 8, 2]),
    ];
    let mut v = Vec::new();
    for (lo, hi) in boxes {
        for x in lo[0]..hi[0] {
            for y in lo[1]..hi[1] {
                for z in lo[2]..hi[2] {
                    v.push([x, y, z]);
                }
            }
        }
    }
    v.sort_unstable();
    v.dedup();
    v
}

const VOXEL: f32 = 0.25;
fn voxel_point(p: [i32; 3]) -> Vec3 {
    Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) * VOXEL - Vec3::splat(1.0)
}

/// Boundary faces and sharp lattice edges of the polycube.
fn polycube() -> (Vec<Patch>, Vec<Feature>) {
    let cells: std::collections::HashSet<[i32; 3]> = cube_voxels().into_iter().collect();
    let occ = |c: [i32; 3]| cells.contains(&c);
    let mut patches = Vec::new();
    let mut sorted: Vec<_> = cells.iter().copied().collect();
    sorted.sort_unstable();
    for &c in &sorted {
        for axis in 0..3 {
            for dir in [-1i32, 1] {
                let mut nb = c;
                nb[axis] += dir;
                if occ(nb) {
                    continue;
                }
                let (u_ax, v_ax) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut o = c;
                if dir > 0 {
                    o[axis] += 1;
                }
                let mut n = Vec3::ZERO;
                n[axis] = dir as f32;
                let mut u = Vec3::ZERO;
                u[u_ax] = VOXEL;
                let mut v = Vec3::ZERO;
                v[v_ax] = VOXEL;
                patches.push(Patch::Square {
                    o: voxel_point(o),
                    u,
                    v,
                    n,
                });
            }
        }
    }
    // A lattice edge along `axis` is sharp unless its 4 surrounding cells form a flat face.
    let mut features = Vec::new();
    let (lo, hi) = (-1, 9);
    for axis in 0..3 {
        let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
        for i in lo..=hi {
            for j in lo..=hi {
                for k in lo..hi {
                    let mut base = [0; 3];
                    base[axis] = k;
                    base[a1] = i;
                    base[a2] = j;
                    let cell = |d1: i32, d2: i32| {
                        let mut c = base;
                        c[a1] -= d1;
                        c[a2] -= d2;
                        occ(c)
                    };
                    let q = [cell(0, 0), cell(1, 0), cell(0, 1), cell(1, 1)];
                    let n = q.iter().filter(|b| **b).count();
                    let diagonal = n == 2 && q[0] == q[3];
                    if n == 1 || n == 3 || diagonal {
                        let mut e = base;
                        e[axis] += 1;
                        features.push(Feature::Segment(voxel_point(base), voxel_point(e)));
                    }
                }
            }
        }
    }
    (patches, features)
}

fn shape_parts(shape: Shape) -> (Vec<Patch>, Vec<Feature>) {
    let tau = std::f32::consts::TAU;
    match shape {
        Shape::Sphere => (vec![Patch::Sphere { r: 1.0 }], vec![]),
        Shape::Cylinder => (
            vec![
                Patch::Tube {
                    r: 0.5,
                    z0: -0.8,
                    z1: 0.8,
                },
                Patch::Disk {
                    r: 0.5,
                    z: 0.8,
                    up: true,
                },
                Patch::Disk {
                    r: 0.5,
                    z: -0.8,
                    up: false,
                },
            ],
            vec![
                Feature::Arc {
                    r: 0.5,
                    z: 0.8,
                    phi0: -std::f32::consts::PI,
                    phi1: std::f32::consts::PI,
                },
                Feature::Arc {
                    r: 0.5,
                    z: -0.8,
                    phi0: -std::f32::consts::PI,
                    phi1: std::f32::consts::PI,
                },
            ],
        ),
        Shape::Cone => (
            vec![
                Patch::ConeSide { r: 0.5, h: 0.8 },
                Patch::SheetWithHole { r: 0.5 },
            ],
            vec![
                Feature::Arc {
                    r: 0.5,
                    z: 0.0,
                    phi0: -std::f32::consts::PI,
                    phi1: std::f32::consts::PI,
                },
                Feature::Point(Vec3::new(0.0, 0.0, 0.8)),
            ],
        ),
        Shape::Icosahedron => {
            let (v, f) = icosahedron();
            let mut edges: Vec<(u32, u32)> = f
                .iter()
                .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
                .map(|(a, b)| (a.min(b), a.max(b)))
                .collect();
            edges.sort_unstable();
            edges.dedup();
            let patches = f
                .iter()
                .map(|t| Patch::Triangle(t.map(|i| v[i as usize])))
                .collect();
            (
                patches,
                edges
                    .into_iter()
                    .map(|(a, b)| Feature::Segment(v[a as usize], v[b as usize]))
                    .collect(),
            )
        }
        Shape::Cubes => polycube(),
        Shape::Wedge1 | Shape::Wedge2 | Shape::Wedge3 => {
            let f = match shape {
                Shape::Wedge1 => wedge1,
                Shape::Wedge2 => wedge2,
                _ => wedge3,
            };
            (
                vec![Patch::Profile { f }],
                vec![Feature::Segment(
                    Vec3::new(0.0, -1.0, 0.0),
                    Vec3::new(0.0, 1.0, 0.0),
                )],
            )
        }
        Shape::HalfPipe => {
            let (c, w, _) = PIPE;
            let (phi0, phi1) = (-tau / 6.0, tau / 6.0);
            (
                vec![Patch::Revolution {
                    g: half_pipe,
                    rho0: c - 2.0 * w,
                    rho1: c + 2.0 * w,
                    phi0,
                    phi1,
                }],
                vec![
                    Feature::Arc {
                        r: c - w,
                        z: 0.0,
                        phi0,
                        phi1,
                    },
                    Feature::Arc {
                        r: c + w,
                        z: 0.0,
                        phi0,
                        phi1,
                    },
                ],
            )
        }
    }
}

/// `n` exact samples of `shape` (area-uniform, or Poisson-disk from 8n candidates) with
/// outward (or upward, for sheets) normals, and the shape's features.
pub fn sample_shape_with(
    shape: Shape,
    n: usize,
    seed: u64,
    method: SampleMethod,
) -> (PointCloud, Vec<Feature>) {
    match method {
        SampleMethod::Uniform => sample_shape(shape, n, seed),
        SampleMethod::Poisson => {
            let (cand, f) = sample_shape(shape, n.saturating_mul(8).max(64), seed);
            let area = shape_parts(shape).0.iter().map(Patch::area).sum();
            (
                subset(&cand, &poisson_select(&cand.positions, area, n, seed)),
                f,
            )
        }
    }
}

/// `n` exact area-uniform samples of `shape` with outward (or upward, for sheets) normals.
pub fn sample_shape(shape: Shape, n: usize, seed: u64) -> (PointCloud, Vec<Feature>) {
    let (patches, features) = shape_parts(shape);
    let mut cdf = Vec::with_capacity(patches.len());
    let mut acc = 0f64;
    for p in &patches {
        acc += p.area();
        cdf.push(acc);
    }
    let mut rng = run_rng(seed);
    let (mut pos, mut nrm) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let x = rng.random::<f64>() * acc;
        let k = cdf.partition_point(|c| *c <= x).min(patches.len() - 1);
        let (p, q) = patches[k].sample(&mut rng);
        pos.push(p);
        nrm.push(q);
    }
    let mut cloud = PointCloud::from_positions(pos);
    cloud.normals = Some(nrm);
    (cloud, features)
}

/// Sharpness s = max(0, 1 − d/(taper·δ)) of every point, d to the nearest feature.
pub fn ground_truth(points: &[Vec3], features: &[Feature], delta: f32) -> Vec<f32> {
    let reach = TAPER * delta;
    points
        .par_iter()
        .map(|p| {
            let d = features
                .iter()
                .map(|f| f.distance(*p))
                .fold(f32::INFINITY, f32::min);
            (1.0 - d / reach).max(0.0)
        })
        .collect()
}

/// Feature edges of a mesh: edges whose two faces meet at more than `degrees` (dihedral).
pub fn mesh_features(mesh: &TriMesh, degrees: f32) -> Vec<Feature> {
    let mut faces_of: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (f, t) in mesh.faces.iter().enumerate() {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            faces_of.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let cos_max = degrees.to_radians().cos();
    let mut edges: Vec<(u32, u32)> = faces_of
        .into_iter()
        .filter(|(_, fs)| {
            fs.len() >= 2
                && fs.iter().enumerate().any(|(i, &a)| {
                    fs[i + 1..]
                        .iter()
                        .any(|&b| mesh.face_normal(a).dot(mesh.face_normal(b)) < cos_max)
                })
        })
        .map(|(e, _)| e)
        .collect();
    edges.sort_unstable();
    edges
        .into_iter()
        .map(|(a, b)| Feature::Segment(mesh.vertices[a as usize], mesh.vertices[b as usize]))
        .collect()
}

/// The straight features as segments (other kinds are left out).
pub fn segments(features: &[Feature]) -> Vec<(Vec3, Vec3)> {
    features
        .iter()
        .filter_map(|f| match *f {
            Feature::Segment(a, b) => Some((a, b)),
            _ => None,
        })
        .collect()
}

/// Ground truth against many segment features, using a tree over segment midpoints.
pub fn ground_truth_segments(points: &[Vec3], features: &[Feature], delta: f32) -> Vec<f32> {
    let curves = CurveIndex::new(segments(features));
    let reach = TAPER * delta;
    points
        .par_iter()
        .map_init(Vec::new, |buf, p| {
            (1.0 - curves.distance_within(*p, reach, buf) / reach).max(0.0)
        })
        .collect()
}

/// Adds `sharpness_gt` computed with the δ of the (clean) cloud.
pub fn attach_ground_truth(
    cloud: &mut PointCloud,
    features: &[Feature],
    many_segments: bool,
) -> f32 {
    let d = delta(&cloud.positions, &KdTree::new(&cloud.positions));
    let gt = if many_segments {
        ground_truth_segments(&cloud.positions, features, d)
    } else {
        ground_truth(&cloud.positions, features, d)
    };
    // Lengths match by construction.
    let _ = cloud.set_attribute("sharpness_gt", AttrData::F32(gt));
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_their_surfaces_with_unit_normals() {
        for shape in [
            Shape::Sphere,
            Shape::Cylinder,
            Shape::Cone,
            Shape::Icosahedron,
            Shape::Cubes,
            Shape::Wedge1,
            Shape::Wedge2,
            Shape::Wedge3,
            Shape::HalfPipe,
        ] {
            let (c, _) = sample_shape(shape, 2000, 1);
            let n = c.normals.as_ref().unwrap();
            assert!(
                n.iter().all(|v| (v.length() - 1.0).abs() < 1e-4),
                "{shape:?}"
            );
            assert!(
                c.positions
                    .iter()
                    .all(|p| p.abs().max_element() <= 1.0 + 1e-5),
                "{shape:?} leaves [-1,1]³"
            );
        }
        let (s, _) = sample_shape(Shape::Sphere, 1000, 2);
        assert!(s.positions.iter().all(|p| (p.length() - 1.0).abs() < 1e-5));
        let (c, _) = sample_shape(Shape::Cylinder, 3000, 2);
        let caps = c
            .positions
            .iter()
            .filter(|p| (p.z.abs() - 0.8).abs() < 1e-6)
            .count() as f32
            / 3000.0;
        // Caps hold 2πr² of 2πr² + 2πr·1.6: 0.238 of the area.
        assert!((caps - 0.238).abs() < 0.03, "{caps}");
    }

    #[test]
    fn ground_truth_is_one_on_features_and_zero_far_away() {
        let (mut c, f) = sample_shape(Shape::Cubes, 40_000, 3);
        let d = attach_ground_truth(&mut c, &f, false);
        let gt = c.attribute_f32("sharpness_gt").unwrap();
        for (p, s) in c.positions.iter().zip(gt) {
            let dist = f
                .iter()
                .map(|e| e.distance(*p))
                .fold(f32::INFINITY, f32::min);
            assert!((*s - (1.0 - dist / (4.0 * d)).max(0.0)).abs() < 1e-6);
        }
        let near = gt.iter().filter(|s| **s > 0.0).count();
        assert!(near > 1000 && near < 30_000, "{near}");
        assert!(gt.iter().any(|s| *s > 0.97));
        let (mut s, f) = sample_shape(Shape::Sphere, 1000, 3);
        attach_ground_truth(&mut s, &f, false);
        assert!(s
            .attribute_f32("sharpness_gt")
            .unwrap()
            .iter()
            .all(|v| *v == 0.0));
    }

    #[test]
    fn polycube_edges_are_found_and_flat_seams_are_not() {
        let (_, f) = polycube();
        // A point in the middle of a flat face shared by two overlapping cubes is far from features.
        let mid_face = Vec3::new(-1.0 + 0.25 * 2.0, -1.0 + 0.25 * 1.5, -1.0);
        let d = f
            .iter()
            .map(|e| e.distance(mid_face))
            .fold(f32::INFINITY, f32::min);
        assert!(d >= 0.25 - 1e-6, "{d}");
        // Every corner of the first cube that stays outside the others is on a feature.
        let corner = voxel_point([0, 0, 0]);
        assert!(f.iter().any(|e| e.distance(corner) < 1e-6));
    }

    #[test]
    fn mesh_ground_truth_matches_the_analytic_cube() {
        let mesh = crate::core::shapes::cube(1.0);
        let feats = mesh_features(&mesh, DIHEDRAL_DEGREES);
        assert_eq!(feats.len(), 12, "the diagonal of each face is not sharp");
        let cloud = crate::core::sampling::sample_uniform(&mesh, 5000, 1);
        let fast = ground_truth_segments(&cloud.positions, &feats, 0.02);
        let slow = ground_truth(&cloud.positions, &feats, 0.02);
        assert_eq!(fast, slow);
    }
}
