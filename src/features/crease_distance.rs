//! The sharpness field from geometry. Where the two faces of a point's neighbourhood (its
//! sheets, refit on the positions of their samples) meet on a crease, the point's distance d
//! to it across its own face gives s = max(0, 1 − d/4δ); where the neighbourhood is one face,
//! s = 0; where two faces make no crease that fits, a third plane between them (a chamfer's
//! strip, on clean input) may, and the nearer of its two creases gives d; else (a fillet) the
//! network's value stays. The network tells edges from fillets and noise, and the faces place
//! the edge to a fraction of δ, where the network's own estimate of d spreads by about a δ
//! (docs/results.md, "Crease distance", stops 45 and 46).

use glam::Vec3;
use rayon::prelude::*;

use crate::core::progress::Progress;
use crate::core::spatial;
use crate::features::edge_points;
use crate::features::jet::{self, Jet};
use crate::features::sheets::{self, Sheet, SheetScratch};
use crate::local::representation::Cloud;

/// Field value at or above which a point's s is recomputed from its faces: every point. The
/// cut model gives the 53° rims of the repo's half-pipe about 0.25, and the faces find them
/// (docs/results.md, stop 45); a gate of 0.3 left them to the network.
pub const DEFAULT_GATE: f32 = 0.0;
/// Radius of the neighbourhood the faces are fitted in, in δ (about 110 points on a face).
pub const RADIUS: f32 = 12.0;
/// Faces meeting at more than 30° (this cosine) make a crease, as the ground truth counts.
const CREASE_COS: f32 = 0.866;
/// A neighbour belongs to a first face when its normal lies within 12° of the sheet's (this
/// cosine): PCA normals blend across an edge, and the blended ones would tilt the face.
const FACE_COS: f32 = 0.978;
/// Fewest samples a face needs.
const MIN_FACE_POINTS: usize = 6;
/// The wedge test reads the samples within this distance of the crease point, in δ.
const WEDGE_RADIUS: f32 = 2.0;
/// Largest mean distance of those samples to the nearer face beyond the faces' own samples'
/// mean distance to theirs (the noise), in δ: a fillet's samples stand off both faces near the
/// virtual crease, a sharp edge's do not.
const WEDGE_TOLERANCE: f32 = 0.1;
/// A neighbour belongs to a first face when it lies within this distance of the sheet's
/// plane, in δ (a parallel face nearby, the other level of a step, is another face); the
/// refit's band is never narrower.
const FACE_BAND: f32 = 1.0;
/// A chamfer strip's samples stand off both faces by more than this many σ of the faces'
/// noise plus `STRIP_OFFSET`.
const STRIP_SIGMAS: f32 = 2.5;
/// The least offset of a chamfer strip's samples from both faces, in δ.
const STRIP_OFFSET: f32 = 0.05;
/// A chamfer strip's samples lie within this of the faces' crease line, in δ (a chamfer of
/// setback r lies 0.7r from it, and reaches r).
const STRIP_REACH: f32 = 8.0;
/// Largest mean distance of the samples near a chamfer's creases to the nearest of its three
/// planes beyond the faces' noise, in δ: a fillet's arc stands off the planes of a chamfer
/// by about 0.08 of its radius there (val: 0.04 → 0.01 kept recall and cut FPR; 0 lost
/// recall; docs/results.md, stop 46).
const STRIP_TOLERANCE: f32 = 0.01;
/// Chamfers are looked for where the faces' noise is under this, in δ: at more, a strip's
/// samples stand off the two faces by no more than the noise does.
const STRIP_NOISE: f32 = 0.3;
/// The chamfer's noise is read from the faces' samples beyond this from their crease, in δ
/// (a fillet's arc reaches 4δ from its virtual crease at the largest generated radius).
const NOISE_CLEARANCE: f32 = 6.0;
/// Alternations of the three planes' refit at a chamfer.
const STRIP_ITERATIONS: usize = 2;
/// Alternations of the faces' refit.
const REFIT_ITERATIONS: usize = 3;
/// Where the faces' noise is at least this, in δ, they are refit on every sample weighted by
/// how likely each face makes it ([`soft_members`]; val at 1.5δ: recall 0.482 → 0.518; run on
/// clean input too, it raised the clean SSE ratio, 0.279 → 0.325; docs/results.md, stop 47).
const SOFT_NOISE: f32 = 0.3;
/// Alternations of the weighted refit.
const SOFT_ITERATIONS: usize = 2;
/// Offsets beyond this, in δ, are other surfaces, not noise, when the faces' noise is measured.
const NOISE_CAP: f32 = 4.0;
/// The refit's band, in standard deviations of the faces' noise.
const BAND_SIGMAS: f32 = 2.5;
/// The F statistic the faces' curvature must pass to bend them (as the smoothing's refit).
const JET_F: f64 = 10.0;

/// Whether a sample at `q` with normal `nq` belongs to the first face through `at` with
/// normal `n`: its normal within `FACE_COS` of the face's, and within `FACE_BAND`·δ of its plane.
fn on_face(q: Vec3, nq: Vec3, at: Vec3, n: Vec3, delta: f32) -> bool {
    nq.dot(n) > FACE_COS && n.dot(q - at).abs() < FACE_BAND * delta
}

/// A first face from the neighbours (in `nbrs`) [`on_face`] of the sheet: the PCA plane of
/// their positions (the normals nearest the edge are blended, and their mean would tilt it).
fn face(c: &Cloud, nbrs: &[u32], p: Vec3, sheet: &Sheet) -> Option<Face> {
    let (n, at, delta) = (sheet.normal, sheet.foot, c.delta);
    let (positions, normals) = (c.positions, c.normals);
    let items = nbrs
        .iter()
        .map(move |&j| (positions[j as usize], normals[j as usize]))
        .filter(move |&(q, nq)| on_face(q, nq, at, n, delta))
        .map(|(q, nq)| (q, nq, 1.0));
    Face::fit(p, n, items)
}

/// One face of a crease: a point on its plane, its unit normal, and the centroid of its samples
/// (which side of the crease the face lies on).
#[derive(Clone, Copy)]
struct Face {
    at: Vec3,
    n: Vec3,
    centroid: Vec3,
}

impl Face {
    /// The PCA plane of the samples `items` (its normal turned toward `n`, its point the foot
    /// of `p`) and their centroid; `None` under `MIN_FACE_POINTS` samples.
    fn fit(
        p: Vec3,
        n: Vec3,
        items: impl Iterator<Item = (Vec3, Vec3, f32)> + Clone,
    ) -> Option<Face> {
        let (count, sum) = items
            .clone()
            .fold((0usize, Vec3::ZERO), |(k, s), (q, _, _)| (k + 1, s + q));
        (count >= MIN_FACE_POINTS).then(|| {
            let (at, n) = jet::pca_plane(p, n, items);
            Face {
                at,
                n,
                centroid: sum / count as f32,
            }
        })
    }

    /// `q`'s coordinate across the face from the crease through `x` along `t` (negative
    /// beyond the crease) and its distance to the face's half-plane.
    fn coords(&self, q: Vec3, x: Vec3, t: Vec3) -> (f32, f32) {
        let mut u = t.cross(self.n);
        if u.dot(self.centroid - x) < 0.0 {
            u = -u;
        }
        let (across, off) = (u.dot(q - x), self.n.dot(q - self.at).abs());
        (
            across,
            if across >= 0.0 {
                off
            } else {
                off.hypot(across)
            },
        )
    }
}

/// Which of the two faces `q` lies nearer to (0 or 1), its coordinate across that face and its
/// distance to it.
fn nearer(faces: &[Face; 2], q: Vec3, x: Vec3, t: Vec3) -> (usize, f32, f32) {
    let (a, b) = (faces[0].coords(q, x, t), faces[1].coords(q, x, t));
    if a.1 <= b.1 {
        (0, a.0, a.1)
    } else {
        (1, b.0, b.1)
    }
}

/// The crease direction of two faces.
fn direction(faces: &[Face; 2]) -> Vec3 {
    faces[0].n.cross(faces[1].n).normalize_or_zero()
}

/// Distance from `q` to the line through `at` along the unit vector `along`.
fn line_distance(q: Vec3, at: Vec3, along: Vec3) -> f32 {
    let v = q - at;
    (v - along * v.dot(along)).length()
}

/// The point nearest `p` where the two faces' planes meet.
fn plane_crease(faces: &[Face; 2], p: Vec3) -> Option<Vec3> {
    let [a, b] = faces;
    sheets::plane_crease(a.at, a.n, b.at, b.n, p, CREASE_COS)
}

/// The samples (of `nbrs`) of face `which`: nearer to it than to the other, within `band` of
/// its plane, and more than `band` across it from the crease `x`: nearer the crease, noise
/// lets the two faces' samples trade places, and the trade pulls both faces outward.
fn members<'a>(
    positions: &'a [Vec3],
    nbrs: &'a [u32],
    faces: [Face; 2],
    x: Vec3,
    band: f32,
    which: usize,
) -> impl Iterator<Item = (Vec3, Vec3, f32)> + Clone + 'a {
    let t = direction(&faces);
    nbrs.iter()
        .map(move |&j| positions[j as usize])
        .filter(move |&q| {
            let (w, across, off) = nearer(&faces, q, x, t);
            w == which && off < band && across > band
        })
        .map(|q| (q, Vec3::ZERO, 1.0))
}

/// The samples (of `nbrs`) of face `which`, each weighted by the chance that it lies on it
/// rather than on the other face under noise `sigma`: a face can make a sample that lies
/// within the band (`BAND_SIGMAS`·σ, at least `FACE_BAND`·δ) of its plane and whose foot on
/// the plane lies on the face's side of the crease `x`, with a likelihood of a normal
/// offset. Near a crease the other face's samples reach the face's plane only from the
/// side of the crease that is not the face's, so the weights keep them apart.
fn soft_members<'a>(
    positions: &'a [Vec3],
    nbrs: &'a [u32],
    faces: [Face; 2],
    x: Vec3,
    sigma: f32,
    delta: f32,
    which: usize,
) -> impl Iterator<Item = (Vec3, Vec3, f32)> + Clone + 'a {
    let t = direction(&faces);
    let band = (BAND_SIGMAS * sigma).max(FACE_BAND * delta);
    let two_var = 2.0 * sigma * sigma;
    let likelihood = move |(across, off): (f32, f32)| {
        if across >= 0.0 && off < band {
            (-(off * off) / two_var).exp()
        } else {
            0.0
        }
    };
    nbrs.iter()
        .map(move |&j| positions[j as usize])
        .map(move |q| {
            let l = faces.map(|f| likelihood(f.coords(q, x, t)));
            let total = l[0] + l[1];
            (
                q,
                Vec3::ZERO,
                if total > 0.0 { l[which] / total } else { 0.0 },
            )
        })
        .filter(|item| item.2 > 1e-3)
}

/// A point's two faces, their crease point and their noise: what its distance is read from.
#[derive(Clone, Copy)]
struct Crossing {
    faces: [Face; 2],
    x: Vec3,
    sigma: f32,
}

impl Crossing {
    /// The crease line, with `p`'s distance to it across its face.
    fn line(&self, p: Vec3) -> CreaseLine {
        CreaseLine {
            distance: self.along_face(p),
            at: self.x,
            along: direction(&self.faces),
        }
    }

    /// The distance of `p` to the crease across the face it lies on: noise moves a point along
    /// its face's normal, so its offset from its own face is the noise and its coordinate
    /// across the face is its distance to the edge. Where `p` lies on the side of both faces,
    /// the mean of the two coordinates weighted by how likely each offset is under the noise;
    /// on one side, that face's; on neither, the distance to the crease point.
    fn along_face(&self, p: Vec3) -> f32 {
        let (x, t) = (self.x, direction(&self.faces));
        let (a, b) = (self.faces[0].coords(p, x, t), self.faces[1].coords(p, x, t));
        match (a.0 >= 0.0, b.0 >= 0.0) {
            (true, true) => {
                let z = (a.1 * a.1 - b.1 * b.1) / (2.0 * self.sigma * self.sigma);
                // On clean input σ is tiny and the nearer face takes all the weight.
                let wa = if z.is_finite() {
                    1.0 / (1.0 + z.clamp(-60.0, 60.0).exp())
                } else if a.1 <= b.1 {
                    1.0
                } else {
                    0.0
                };
                wa * a.0 + (1.0 - wa) * b.0
            }
            (true, false) => a.0,
            (false, true) => b.0,
            (false, false) => x.distance(p),
        }
    }
}

/// The two faces of a point's crease, refit on their samples' positions.
struct Fit {
    /// The faces' tangent planes at the crease point.
    faces: [Face; 2],
    /// The faces' surfaces (planes where their curvature is not significant).
    jets: [Jet; 2],
    /// The crease point nearest the point.
    x: Vec3,
    /// The noise along the faces' normals (input units).
    sigma: f32,
}

/// The faces refit by alternation from the `first` ones: every neighbour joins the face it is
/// nearer to ([`members`], band `BAND_SIGMAS` times the noise the faces show, at least
/// `FACE_BAND`·δ) and each face becomes the PCA plane of its samples; at noise, two more
/// rounds weigh every sample by how likely each face makes it ([`soft_members`]); then each
/// face becomes the quadric of its samples, and the crease the nearest point where the two
/// meet. Noise blurs the normals that chose the first faces; the positions do not depend on
/// them. `None` when the faces stop making a crease.
fn refit(c: &Cloud, nbrs: &[u32], p: Vec3, mut faces: [Face; 2]) -> Option<Fit> {
    let positions = c.positions;
    let mut x = plane_crease(&faces, p)?;
    let (mut sigma, mut band) = (0.0, 0.0);
    for _ in 0..REFIT_ITERATIONS {
        let t = direction(&faces);
        let (mut sum, mut k) = (0.0f32, 0usize);
        for &j in nbrs {
            let off = nearer(&faces, positions[j as usize], x, t).2;
            if off < NOISE_CAP * c.delta {
                sum += off;
                k += 1;
            }
        }
        // The mean |offset| of a normal distribution is 0.8σ.
        sigma = sum / k.max(1) as f32 / 0.8;
        band = (BAND_SIGMAS * sigma).max(FACE_BAND * c.delta);
        let old = faces;
        for (which, face) in faces.iter_mut().enumerate() {
            *face = Face::fit(p, face.n, members(positions, nbrs, old, x, band, which))?;
        }
        x = plane_crease(&faces, p)?;
    }
    // At noise the band leaves out the samples within 2.5σ of the crease, and the planes
    // reach the crease from far away: weigh every sample by how likely each face makes it.
    let soft = sigma >= SOFT_NOISE * c.delta;
    if soft {
        for _ in 0..SOFT_ITERATIONS {
            let old = faces;
            for (which, face) in faces.iter_mut().enumerate() {
                let items = soft_members(positions, nbrs, old, x, sigma, c.delta, which);
                *face = Face::fit(p, face.n, items)?;
            }
            x = plane_crease(&faces, p)?;
        }
    }
    // Curved faces (a hole's wall, a revolved part) stand off their planes near the crease.
    let jet = |which: usize| {
        let (at, n) = (faces[which].at, faces[which].n);
        if soft {
            let items = soft_members(positions, nbrs, faces, x, sigma, c.delta, which);
            jet::fit_jet(at, n, items, JET_F)
        } else {
            jet::fit_jet(
                at,
                n,
                members(positions, nbrs, faces, x, band, which),
                JET_F,
            )
        }
    };
    let jets = [jet(0)?, jet(1)?];
    x = sheets::jet_crease(&jets[0], &jets[1], x, CREASE_COS)?;
    for (face, jet) in faces.iter_mut().zip(&jets) {
        let (at, n) = jet.under(x);
        face.at = at;
        face.n = if n.dot(face.n) < 0.0 { -n } else { n };
    }
    Some(Fit {
        faces,
        jets,
        x,
        sigma,
    })
}

impl Fit {
    /// The wedge test: the samples within `WEDGE_RADIUS` of the crease point lie as close to
    /// the nearer face as the faces' own samples lie to theirs (their noise), within
    /// `WEDGE_TOLERANCE`.
    fn wedge_fits(&self, c: &Cloud, nbrs: &[u32]) -> bool {
        let [a, b] = self.faces;
        let (mut near, mut n_near, mut own, mut n_own) = (0.0f32, 0usize, 0.0f32, 0usize);
        for &j in nbrs {
            let (q, nq) = (c.positions[j as usize], c.normals[j as usize]);
            let off = self.jets[0]
                .residual(q)
                .abs()
                .min(self.jets[1].residual(q).abs());
            if q.distance(self.x) < WEDGE_RADIUS * c.delta {
                near += off;
                n_near += 1;
            } else if on_face(q, nq, a.at, a.n, c.delta) || on_face(q, nq, b.at, b.n, c.delta) {
                own += off;
                n_own += 1;
            }
        }
        let noise = own / n_own.max(1) as f32;
        n_near == 0 || near / (n_near as f32) < noise + WEDGE_TOLERANCE * c.delta
    }

    /// The faces, crease point and noise of the fit.
    fn crossing(&self) -> Crossing {
        Crossing {
            faces: self.faces,
            x: self.x,
            sigma: self.sigma,
        }
    }
}

/// The faces' noise σ: the mean distance of their samples more than `NOISE_CLEARANCE` from
/// their crease line (through `x` along `t`) to their planes, over 0.8 (the mean |offset| of
/// a normal distribution is 0.8σ). Nearer the line, a fillet's arc would count as noise.
fn noise_of(c: &Cloud, nbrs: &[u32], faces: &[Face; 2], x: Vec3, t: Vec3) -> f32 {
    let (mut sum, mut k) = (0.0f32, 0usize);
    for &j in nbrs {
        let (q, nq) = (c.positions[j as usize], c.normals[j as usize]);
        if line_distance(q, x, t) < NOISE_CLEARANCE * c.delta {
            continue;
        }
        for f in faces {
            if on_face(q, nq, f.at, f.n, c.delta) {
                sum += f.n.dot(q - f.at).abs();
                k += 1;
            }
        }
    }
    sum / k.max(1) as f32 / 0.8
}

/// A chamfer: where the two faces' crease does not fit, the samples near it that stand off
/// both faces may lie on a third plane between them (a strip 1–6δ wide, turned by more than
/// 30° from each), which meets each face on a crease of its own. The three planes are refit
/// on the samples nearest each; the crossing of the crease nearer `p`, or `None` when the
/// samples near the two creases do not fit the planes to within the noise.
fn chamfer(c: &Cloud, nbrs: &[u32], p: Vec3, first: [Face; 2]) -> Option<Crossing> {
    let positions = c.positions;
    let x0 = plane_crease(&first, p)?;
    let t = direction(&first);
    let sigma = noise_of(c, nbrs, &first, x0, t);
    if sigma >= STRIP_NOISE * c.delta {
        return None;
    }
    let reach = STRIP_REACH * c.delta;
    let near_line = |q: Vec3| line_distance(q, x0, t) < reach;
    let min_off = STRIP_SIGMAS * sigma + STRIP_OFFSET * c.delta;
    let off = |f: &Face, q: Vec3| f.n.dot(q - f.at).abs();
    let seed = nbrs
        .iter()
        .map(|&j| (positions[j as usize], c.normals[j as usize]))
        .filter(|&(q, _)| {
            near_line(q) && off(&first[0], q) > min_off && off(&first[1], q) > min_off
        })
        .map(|(q, nq)| (q, nq, 1.0));
    // The seed's own normals orient its plane (PCA planes are kept within 45° of the hint).
    let mid = seed
        .clone()
        .fold(Vec3::ZERO, |s, (_, nq, _)| s + nq)
        .normalize_or_zero();
    let mut planes = [first[0], first[1], Face::fit(x0, mid, seed)?];
    for _ in 0..STRIP_ITERATIONS {
        let old = planes;
        let nearest = |q: Vec3| {
            (0..3)
                .min_by(|&i, &k| off(&old[i], q).total_cmp(&off(&old[k], q)))
                .unwrap_or(0)
        };
        for (which, plane) in planes.iter_mut().enumerate() {
            let items = nbrs
                .iter()
                .map(|&j| positions[j as usize])
                .filter(|&q| nearest(q) == which)
                .filter(|&q| off(&old[which], q) < (BAND_SIGMAS * sigma).max(FACE_BAND * c.delta))
                .map(|q| (q, Vec3::ZERO, 1.0));
            *plane = Face::fit(p, plane.n, items)?;
        }
    }
    // The middle plane turns from each outer one by part of the angle between those two.
    let angle = |i: usize, k: usize| planes[i].n.dot(planes[k].n).clamp(-1.0, 1.0).acos();
    let middle = (0..3)
        .min_by(|&m, &o| {
            let gap = |m: usize| {
                let (i, k) = ((m + 1) % 3, (m + 2) % 3);
                (angle(i, m) + angle(m, k) - angle(i, k)).abs()
            };
            gap(m).total_cmp(&gap(o))
        })
        .unwrap_or(2);
    let strip = planes[middle];
    let (a, b) = (planes[(middle + 1) % 3], planes[(middle + 2) % 3]);
    let turns = |n: Vec3| (0.0..CREASE_COS).contains(&strip.n.dot(n));
    if !turns(a.n) || !turns(b.n) {
        return None;
    }
    let crossings = [[a, strip], [b, strip]]
        .map(|faces| plane_crease(&faces, p).map(|x| Crossing { faces, x, sigma }));
    let [Some(ca), Some(cb)] = crossings else {
        return None;
    };
    // The samples near either crease, and those nearest the strip, lie on their planes: a
    // fillet's arc bows off the strip's plane.
    let (mut near, mut k_near, mut on_strip, mut k_strip) = (0.0f32, 0usize, 0.0f32, 0usize);
    for &j in nbrs {
        let q = positions[j as usize];
        let offs = planes.map(|f| off(&f, q));
        let least = offs.iter().copied().fold(f32::INFINITY, f32::min);
        if q.distance(ca.x).min(q.distance(cb.x)) < WEDGE_RADIUS * c.delta {
            near += least;
            k_near += 1;
        }
        if offs[middle] == least && near_line(q) {
            on_strip += least;
            k_strip += 1;
        }
    }
    let allowed = 0.8 * sigma + STRIP_TOLERANCE * c.delta;
    if k_near < MIN_FACE_POINTS
        || near / k_near as f32 > allowed
        || on_strip / k_strip.max(1) as f32 > allowed
    {
        return None;
    }
    let (da, db) = (ca.along_face(p), cb.along_face(p));
    Some(if da <= db { ca } else { cb })
}

/// What the faces of a point's neighbourhood say about it.
enum Reading {
    /// Two faces meet on a crease that fits the samples.
    Crease(Crossing),
    /// One face: the neighbourhood's normals form a single mode, so nothing sharp lies within
    /// `RADIUS`.
    Smooth,
    /// Two faces without a crease that fits (a fillet, too few samples): the network decides.
    Undecided,
}

/// The crease of point `i`'s two faces and its distance to it (input units). With `wedge`, a
/// crease whose samples do not fit a wedge is undecided; with `split`, one mode of normals that
/// blends two faces of a shallow edge is split into them (`SheetScratch::split_blend`), and
/// two faces whose crease does not fit are tried as the outer faces of a [`chamfer`].
fn read(c: &Cloud, i: usize, wedge: bool, split: bool, s: &mut SheetScratch) -> Reading {
    let p = c.positions[i];
    s.split_blend = split;
    sheets::fit(c, p, RADIUS * c.delta, false, s);
    if s.sheets.len() == 1 {
        return Reading::Smooth;
    }
    let line = (|| {
        let (a, b) = edge_points::crease_of(s, p, c.delta, CREASE_COS)?.sheets();
        let nbrs = s.neighbours();
        let first = [face(c, nbrs, p, &a)?, face(c, nbrs, p, &b)?];
        if let Some(fit) = refit(c, nbrs, p, first) {
            if !wedge || fit.wedge_fits(c, nbrs) {
                return Some(fit.crossing());
            }
        }
        if split {
            chamfer(c, nbrs, p, first)
        } else {
            None
        }
    })();
    line.map_or(Reading::Undecided, Reading::Crease)
}

/// A point's crease: its distance to it and the line the two faces meet on.
#[derive(Debug, Clone, Copy)]
pub struct CreaseLine {
    /// Distance across the point's own face, in input units.
    pub distance: f32,
    /// The crease point nearest the point.
    pub at: Vec3,
    /// Unit direction of the crease line.
    pub along: Vec3,
}

impl CreaseLine {
    /// Distance from `q` to the crease line, in input units.
    pub fn line_distance(&self, q: Vec3) -> f32 {
        line_distance(q, self.at, self.along)
    }
}

/// The crease of each point of `at` (in that order), `None` where none fits. `wedge` keeps
/// the fillet test of [`refine`]; a cloud whose field already says where edges are (one
/// carried from a sparser cloud whose upsampled edges are rounded) may skip it.
pub fn creases_at(
    c: &Cloud,
    at: &[u32],
    wedge: bool,
    progress: &Progress,
) -> Vec<Option<CreaseLine>> {
    progress.map_indexed(at.len(), "crease distance", |j| {
        thread_local!(static S: std::cell::RefCell<SheetScratch> = std::cell::RefCell::new(SheetScratch::default()));
        let i = at[j] as usize;
        S.with(|s| match read(c, i, wedge, false, &mut s.borrow_mut()) {
            Reading::Crease(crossing) => Some(crossing.line(c.positions[i])),
            Reading::Smooth | Reading::Undecided => None,
        })
    })
}

/// `field` (one value per point of `c`) with every value at or above `gate` replaced from the
/// point's faces: max(0, 1 − d/4δ) where two faces meet on a crease that fits, d the point's
/// distance to it across its own face and δ the tangential one
/// ([`spatial::tangential_delta`]: noise along the normals does not change the surface's
/// sampling); 0 where the neighbourhood is one face (its normals one mode, a blend of two
/// split first); the nearer crease of a chamfer where two faces make no crease that fits
/// but a strip between them does; else the network's value. Where the faces
/// show noise, the crease point is pooled along the edge ([`pooled`]).
pub fn refine(c: &Cloud, field: &[f32], gate: f32, progress: &Progress) -> Vec<f32> {
    let four_delta = 4.0 * spatial::tangential_delta(c.positions, c.normals, c.tree);
    let readings = progress.map_indexed(field.len(), "crease distance", |i| {
        thread_local!(static S: std::cell::RefCell<SheetScratch> = std::cell::RefCell::new(SheetScratch::default()));
        (field[i] >= gate).then(|| S.with(|s| read(c, i, true, true, &mut s.borrow_mut())))
    });
    (0..field.len())
        .into_par_iter()
        .map_init(Vec::new, |nbrs, i| match &readings[i] {
            None | Some(Reading::Undecided) => field[i],
            Some(Reading::Smooth) => 0.0,
            Some(Reading::Crease(own)) => {
                let d = if own.sigma >= POOL_NOISE * c.delta {
                    pooled(c, &readings, i, own, nbrs)
                } else {
                    own.along_face(c.positions[i])
                };
                (1.0 - d / four_delta).max(0.0)
            }
        })
        .collect()
}

/// Point `i`'s distance across its face to the mean of the crease points of its neighbours
/// within `POOL_RADIUS` on the same crease (lines within `POOL_COS` of parallel, crease points
/// within `POOL_OFFSET` of its line), each moved along the line to `i`'s cross-section: at
/// noise one point's faces place the crease to most of a δ, and its neighbours' faces along
/// the edge are fitted to other samples.
fn pooled(
    c: &Cloud,
    readings: &[Option<Reading>],
    i: usize,
    own: &Crossing,
    nbrs: &mut Vec<u32>,
) -> f32 {
    let t = direction(&own.faces);
    c.tree
        .within_into(c.positions[i], POOL_RADIUS * c.delta, nbrs);
    let (mut sum, mut n) = (Vec3::ZERO, 0usize);
    for &j in nbrs.iter() {
        if let Some(Reading::Crease(other)) = &readings[j as usize] {
            let v = other.x - own.x;
            let off = v - t * v.dot(t);
            if direction(&other.faces).dot(t).abs() > POOL_COS
                && off.length() < POOL_OFFSET * c.delta
            {
                sum += off;
                n += 1;
            }
        }
    }
    let mut mean = *own;
    if n > 0 {
        mean.x += sum / n as f32;
    }
    mean.along_face(c.positions[i])
}

/// Neighbours within this, in δ, pool their crease points (val: at 1.5δ, recall 0.486 →
/// 0.514 at 6δ and 0.515 at 10δ, where clean recall fell by 0.006; docs/results.md, stop 45).
const POOL_RADIUS: f32 = 6.0;
/// Their crease lines within 10° of parallel (cosine).
const POOL_COS: f32 = 0.985;
/// Their crease points within this of the point's line, in δ.
const POOL_OFFSET: f32 = 1.5;
/// Crease points are pooled where the faces' noise is at least this, in δ: clean, one point's
/// faces place the crease well, and pooling cost corners a little.
const POOL_NOISE: f32 = 0.3;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::normals;
    use crate::core::spatial::{delta, KdTree};

    /// Samples of the 90° ridge z = 0 (x < 0) ∪ x = 0 (z < 0) on a jittered grid of spacing h,
    /// with a fillet of radius `fillet` (0: none) in place of the edge.
    fn ridge(h: f32, fillet: f32) -> Vec<Vec3> {
        let jitter = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        let mut p = Vec::new();
        let n = (1.0 / h) as i32;
        for j in -n..=n {
            for i in 0..2 * n {
                // Arc length t along the profile from the top face (x < 0) down the side.
                let t = -1.0 + (i as f32 + 0.5 + 0.3 * jitter(i, j)) * h;
                let y = (j as f32 + 0.3 * jitter(j, i)) * h;
                let arc = std::f32::consts::FRAC_PI_2 * fillet;
                let q = if t < -fillet {
                    Vec3::new(t, y, 0.0)
                } else if t > -fillet + arc {
                    Vec3::new(0.0, y, -(t - (-fillet + arc)) - fillet)
                } else {
                    let a = (t + fillet) / fillet.max(1e-9);
                    Vec3::new(-fillet + fillet * a.sin(), y, -fillet + fillet * a.cos())
                };
                p.push(q);
            }
        }
        p
    }

    /// Samples of the 90° ridge of [`ridge`] with a chamfer of setback `r` in place of the
    /// edge (a 45° strip between (−r, 0) and (0, −r) in x, z), on a jittered grid of spacing
    /// h, each with its distance to the nearer of the chamfer's two edges.
    fn chamfered(h: f32, r: f32) -> Vec<(Vec3, f32)> {
        let jitter = |i: i32, j: i32| ((i * 7919 + j * 104_729) % 1000) as f32 / 1000.0 - 0.5;
        let (n, w) = ((1.0 / h) as i32, r * std::f32::consts::SQRT_2);
        let mut p = Vec::new();
        for j in -n..=n {
            for i in 0..2 * n {
                // Arc length t along the profile; the strip is |t| < w/2.
                let t = -1.0 + (i as f32 + 0.5 + 0.3 * jitter(i, j)) * h;
                let y = (j as f32 + 0.3 * jitter(j, i)) * h;
                let q = if t < -w / 2.0 {
                    Vec3::new(t + w / 2.0 - r, y, 0.0)
                } else if t > w / 2.0 {
                    Vec3::new(0.0, y, -r - (t - w / 2.0))
                } else {
                    let s = (t + w / 2.0) / std::f32::consts::SQRT_2;
                    Vec3::new(-r + s, y, -s)
                };
                p.push((q, (t.abs() - w / 2.0).abs()));
            }
        }
        p
    }

    /// The refined field on `pos` from a field of 0.5 everywhere, with its δ.
    fn refined(pos: &[Vec3]) -> (Vec<f32>, f32) {
        let tree = KdTree::new(pos);
        let nrm = normals::compute(pos, &tree, normals::DEFAULT_K, &Progress::hidden());
        let d = delta(pos, &tree);
        let c = Cloud {
            positions: pos,
            normals: &nrm,
            tree: &tree,
            delta: d,
        };
        (
            refine(&c, &vec![0.5; pos.len()], DEFAULT_GATE, &Progress::hidden()),
            d,
        )
    }

    #[test]
    fn near_a_sharp_ridge_the_field_is_the_distance_to_it() {
        let pos = ridge(0.02, 0.0);
        let (s, d) = refined(&pos);
        // Points within 3δ of the edge line (x = z = 0), away from the open borders.
        let (mut err, mut n) = (0.0f32, 0);
        for (q, v) in pos.iter().zip(&s) {
            let dist = (q.x * q.x + q.z * q.z).sqrt();
            if dist < 3.0 * d && q.y.abs() < 0.6 {
                let truth = 1.0 - dist / (4.0 * d);
                err += (v - truth).abs();
                n += 1;
            }
        }
        let mean = err / n as f32;
        assert!(n > 100, "{n}");
        // 0.05 is a fifth of δ in distance.
        assert!(mean < 0.05, "mean |s − truth| {mean} over {n} points");
    }

    #[test]
    fn on_a_plane_the_field_is_zero_and_on_a_fillet_it_is_left_to_the_network() {
        let mesh_plane: Vec<Vec3> = ridge(0.02, 0.0)
            .into_iter()
            .filter(|q| q.z == 0.0)
            .collect();
        let (s, _) = refined(&mesh_plane);
        assert!(s.iter().all(|&v| v == 0.0), "a plane is one face");
        // A fillet of radius about 2δ: the faces' planes meet on a virtual crease, but the
        // samples there stand off both, so the network's value stays.
        let pos = ridge(0.02, 0.04);
        let (s, d) = refined(&pos);
        assert!(
            0.04 / d > 1.5 && 0.04 / d < 3.0,
            "fillet radius {} δ",
            0.04 / d
        );
        // Away from the fillet the neighbourhood is one face (0); a point that took a crease
        // has any other value.
        let moved = s.iter().filter(|&&v| v != 0.5 && v != 0.0).count();
        assert!(
            (moved as f32) < 0.02 * s.len() as f32,
            "{moved} of {} points took a crease on a fillet",
            s.len()
        );
        let kept = pos
            .iter()
            .zip(&s)
            .filter(|(q, &v)| v == 0.5 && (q.x + 0.04).max(0.0).hypot((q.z + 0.04).max(0.0)) < 0.1)
            .count();
        assert!(
            kept > 100,
            "only {kept} points near the fillet kept the network's value"
        );
    }

    #[test]
    fn regression_the_half_pipe_s_53_degree_rims_are_found_though_their_normals_blend() {
        // With about 90 neighbours in 12δ, the PCA normals of a rim blend the plane's and the
        // groove's: the densest mode lay between them, one face, and no rim point had a crease
        // (recall 0.16 from a field of zeros read everywhere; 0.82 with the blend split).
        use crate::data::synth::{self, Shape};
        let (mut cloud, features) = synth::sample_shape(Shape::HalfPipe, 20_000, 1);
        synth::attach_ground_truth(&mut cloud, &features, false);
        let gt = cloud
            .attribute_f32("sharpness_gt")
            .expect("ground truth")
            .to_vec();
        let pos = &cloud.positions;
        let tree = KdTree::new(pos);
        let nrm = normals::compute(pos, &tree, normals::DEFAULT_K, &Progress::hidden());
        let c = Cloud {
            positions: pos,
            normals: &nrm,
            tree: &tree,
            delta: delta(pos, &tree),
        };
        let s = refine(&c, &vec![0.0; pos.len()], DEFAULT_GATE, &Progress::hidden());
        let sharp: Vec<bool> = gt.iter().map(|&g| g >= 0.75).collect();
        let found = s
            .iter()
            .zip(&sharp)
            .filter(|(&v, &t)| t && v >= 0.75)
            .count();
        let false_pos = s
            .iter()
            .zip(&sharp)
            .filter(|(&v, &t)| !t && v >= 0.75)
            .count();
        let n = sharp.iter().filter(|&&t| t).count();
        let recall = found as f32 / n as f32;
        let fpr = false_pos as f32 / (pos.len() - n) as f32;
        assert!(recall > 0.7, "recall {recall} over {n} rim points");
        assert!(fpr < 0.005, "false-positive rate {fpr}");
    }

    /// The ridge with noise of `sigma` along the faces' normals, and its clean samples.
    fn noisy_ridge(h: f32, sigma: f32, seed: u64) -> (Vec<Vec3>, Vec<Vec3>) {
        use rand::SeedableRng;
        use rand_distr::Distribution;
        let clean = ridge(h, 0.0);
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let noise = rand_distr::Normal::new(0.0f32, sigma).expect("σ > 0");
        let noisy = clean
            .iter()
            .map(|&q| {
                let e = noise.sample(&mut rng);
                q + if q.z == 0.0 { Vec3::Z * e } else { Vec3::X * e }
            })
            .collect();
        (clean, noisy)
    }

    /// The ridge at spacing 0.01 with 1.5δ of noise: clean samples, noisy ones, clean δ.
    fn ridge_at_1_5_delta(seed: u64) -> (Vec<Vec3>, Vec<Vec3>, f32) {
        let h = 0.01;
        let d_clean = {
            let clean = ridge(h, 0.0);
            delta(&clean, &KdTree::new(&clean))
        };
        let (clean, noisy) = noisy_ridge(h, 1.5 * d_clean, seed);
        (clean, noisy, d_clean)
    }

    #[test]
    fn at_noise_the_distance_is_read_across_the_points_own_face() {
        let (clean, noisy, d_clean) = ridge_at_1_5_delta(3);
        let (s, _) = refined(&noisy);
        let (mut sharp, mut found, mut far, mut false_pos) = (0, 0, 0, 0);
        for (q, v) in clean.iter().zip(&s) {
            let d = (q.x * q.x + q.z * q.z).sqrt() / d_clean;
            if q.y.abs() > 0.6 {
                continue;
            }
            if d < 1.0 {
                sharp += 1;
                found += (*v >= 0.75) as usize;
            } else if (2.0..4.0).contains(&d) {
                far += 1;
                false_pos += (*v >= 0.75) as usize;
            }
        }
        let (recall, fpr) = (found as f32 / sharp as f32, false_pos as f32 / far as f32);
        assert!(sharp > 150 && far > 300, "{sharp} {far}");
        assert!(recall > 0.5, "recall {recall} of the points within 1δ");
        assert!(fpr < 0.05, "{fpr} of the points 2–4δ away read as sharp");
    }

    #[test]
    fn at_noise_crease_points_pooled_along_the_edge_find_more_of_it() {
        let (clean, noisy, d_clean) = ridge_at_1_5_delta(5);
        let tree = KdTree::new(&noisy);
        let nrm = normals::compute(&noisy, &tree, normals::DEFAULT_K, &Progress::hidden());
        let c = Cloud {
            positions: &noisy,
            normals: &nrm,
            tree: &tree,
            delta: delta(&noisy, &tree),
        };
        let pooled = refine(&c, &vec![0.5; noisy.len()], 0.0, &Progress::hidden());
        // Each point's own crease, as before pooling.
        let all: Vec<u32> = (0..noisy.len() as u32).collect();
        let four_delta = 4.0 * spatial::tangential_delta(&noisy, &nrm, &tree);
        let own: Vec<f32> = creases_at(&c, &all, true, &Progress::hidden())
            .iter()
            .zip(&pooled)
            .map(|(l, &p)| l.map_or(p, |l| (1.0 - l.distance / four_delta).max(0.0)))
            .collect();
        let recall = |s: &[f32]| {
            let (mut sharp, mut found) = (0, 0);
            for (q, v) in clean.iter().zip(s) {
                if q.y.abs() < 0.6 && (q.x * q.x + q.z * q.z).sqrt() < d_clean {
                    sharp += 1;
                    found += (*v >= 0.75) as usize;
                }
            }
            found as f32 / sharp as f32
        };
        let (a, b) = (recall(&own), recall(&pooled));
        assert!(b > a + 0.02, "recall within 1δ: own crease {a}, pooled {b}");
    }

    /// Stop 47: at noise the refit's band (2.5σ) left out every sample within 3.75δ of the
    /// crease, so the two planes reached it from 4–12δ away, and their tilt placed it far
    /// off; weighted, the samples near the crease take part.
    #[test]
    fn at_noise_the_faces_weigh_the_samples_near_the_crease_and_place_it_nearer() {
        let (mut sum, mut n) = (0.0f32, 0usize);
        for seed in [5, 6] {
            let (clean, noisy, d_clean) = ridge_at_1_5_delta(seed);
            let tree = KdTree::new(&noisy);
            let nrm = normals::compute(&noisy, &tree, normals::DEFAULT_K, &Progress::hidden());
            let c = Cloud {
                positions: &noisy,
                normals: &nrm,
                tree: &tree,
                delta: delta(&noisy, &tree),
            };
            let near: Vec<u32> = (0..clean.len() as u32)
                .filter(|&i| {
                    let q = clean[i as usize];
                    q.y.abs() < 0.6 && q.x.hypot(q.z) < d_clean
                })
                .collect();
            for (line, &i) in creases_at(&c, &near, true, &Progress::hidden())
                .iter()
                .zip(&near)
            {
                let Some(line) = line else { continue };
                // The crease point in the point's cross-section, against the edge x = z = 0.
                let at = line.at - line.along * ((line.at.y - noisy[i as usize].y) / line.along.y);
                sum += (at.x * at.x + at.z * at.z) / (d_clean * d_clean);
                n += 1;
            }
        }
        let rms = (sum / n as f32).sqrt();
        assert!(n > 400, "{n} points took a crease");
        assert!(rms < 0.45, "crease point {rms}δ (RMS) off the edge");
    }

    /// Stop 46: at a chamfer 2–3δ wide, the two faces' crease lies off the surface, in the
    /// strip, and failed the wedge test; the network, undecided there, gave 0.5–0.7. On the
    /// generated val parts the 45° edges (chamfers) held half the missed sharp points.
    #[test]
    fn regression_both_edges_of_a_chamfer_are_found() {
        let h = 0.01;
        for r in [2.0f32, 3.0] {
            let pts = chamfered(h, r * h);
            let pos: Vec<Vec3> = pts.iter().map(|p| p.0).collect();
            let (f, d) = refined(&pos);
            // Away from the patch's borders, which the chamfer model does not cover.
            let (mut hit, mut sharp) = (0usize, 0usize);
            for (i, &(q, e)) in pts.iter().enumerate() {
                if q.y.abs() < 0.5 && e < 0.75 * d {
                    sharp += 1;
                    hit += (f[i] >= 0.75) as usize;
                }
            }
            // Measured 0.884 and 0.550; before, 0.000 at 2δ.
            let recall = hit as f32 / sharp as f32;
            let least = if r < 2.5 { 0.75 } else { 0.4 };
            assert!(
                recall > least,
                "chamfer of {r}δ: recall {recall} (≤ {least})"
            );
        }
    }
}
