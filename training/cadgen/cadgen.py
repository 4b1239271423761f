"""Procedural CAD parts with exact sharp feature curves (issue #12, deliverable 1).

A part is built from a random base (a box, an extruded random polygon, a revolved profile or a
cylinder) and a few random operations (through holes, blind pockets, bosses, slots, steps) on
random planar faces (drawn by area, in each face's own frame),
then chamfers and fillets of random radius on random edges. With `cuts`, one or more random
planes also slice the part first, so its edges meet at any angle, not mostly at 90 degrees. The fillet radii are drawn in
units of the target sampling distance delta (0.5-4 delta): they are the hard negatives,
smooth and curved but not sharp.

The sharp curves come from the B-rep, not from the mesh: an edge is sharp when its two faces'
normals differ by more than `angle_deg` along it. Fillet borders (tangent-continuous) and
periodic seams (one face on both sides) are not sharp. Each sharp edge is sampled as a
polyline with a step of `delta / 4`.

Everything is seeded: the same seed and version give the same part, mesh and curves.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

GENERATOR_VERSION = "cadgen-2"


@dataclass
class Part:
    """A generated part: its mesh, its sharp curves, and how it was made."""

    seed: int
    vertices: np.ndarray  # (n, 3) float64
    triangles: np.ndarray  # (m, 3) int64
    curves: list[np.ndarray]  # polylines (k, 3), one per sharp edge
    delta: float  # target sampling distance the radii were drawn in
    recipe: list[dict] = field(default_factory=list)

    def digest(self) -> str:
        """sha256 of the mesh and curves, rounded to 1e-9, for determinism checks."""
        h = hashlib.sha256()
        h.update(np.round(self.vertices, 9).tobytes())
        h.update(self.triangles.astype(np.int64).tobytes())
        for c in self.curves:
            h.update(np.round(c, 9).tobytes())
        return h.hexdigest()


def _base(rng: np.random.Generator, recipe: list):
    from build123d import Box, Cylinder, Plane, Polygon, Polyline, Rot, extrude, make_face, revolve, Axis

    kind = rng.choice(["box", "prism", "revolve", "cylinder"], p=[0.35, 0.3, 0.2, 0.15])
    if kind == "box":
        dims = rng.uniform(30, 80, 3)
        recipe.append({"op": "box", "dims": dims.round(3).tolist()})
        return Box(*dims), float(dims.min())
    if kind == "cylinder":
        r, h = rng.uniform(15, 40), rng.uniform(20, 70)
        recipe.append({"op": "cylinder", "r": round(r, 3), "h": round(h, 3)})
        return Cylinder(r, h), float(min(2 * r, h))
    if kind == "prism":
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * math.pi, n))
        # Spread the angles so no edge is degenerate.
        ang = ang * 0.5 + np.linspace(0, 2 * math.pi, n, endpoint=False) * 0.5
        rad = rng.uniform(20, 40, n)
        pts = [(float(r * math.cos(a)), float(r * math.sin(a))) for r, a in zip(rad, ang)]
        h = rng.uniform(15, 50)
        recipe.append({"op": "prism", "n": n, "h": round(h, 3)})
        return extrude(make_face(Polygon(*pts, align=None)), h), float(min(h, rad.min()))
    # A stepped revolved profile: radii and heights of 2-4 steps.
    steps = int(rng.integers(2, 5))
    radii = rng.uniform(10, 40, steps)
    heights = np.cumsum(rng.uniform(8, 25, steps))
    pts = [(0.0, 0.0)]
    z = 0.0
    for r, h in zip(radii, heights):
        pts += [(float(r), float(z)), (float(r), float(h))]
        z = float(h)
    pts += [(0.0, z)]
    recipe.append({"op": "revolve", "radii": radii.round(3).tolist(), "heights": heights.round(3).tolist()})
    profile = make_face(Plane.XZ * Polyline(*pts, close=True))
    return revolve(profile, Axis.Z), float(min(radii.min(), np.diff(np.r_[0, heights]).min()))


def _planar_face(part, rng):
    """A planar face drawn with probability proportional to its area, or None."""
    from build123d import GeomType

    faces = [f for f in part.faces() if f.geom_type == GeomType.PLANE and f.area > 1.0]
    if not faces:
        return None
    w = np.array([f.area for f in faces])
    return faces[int(rng.choice(len(faces), p=w / w.sum()))]


def _feature(part, rng, size, recipe):
    """One operation on a random planar face, in that face's frame (z = outward normal)."""
    from build123d import Box, Cylinder, Plane, Pos, SlotOverall, extrude

    face = _planar_face(part, rng)
    if face is None:
        return part
    op = rng.choice(["hole", "pocket", "boss", "slot", "step"])
    reach = math.sqrt(face.area)
    u, v = rng.uniform(-0.2, 0.2, 2) * reach
    s = float(rng.uniform(0.15, 0.35) * min(size, reach))
    depth = float(rng.uniform(0.15, 0.4) * size)
    eps = 0.01
    frame = Plane(face).location * Pos(float(u), float(v), 0)
    try:
        if op == "hole":
            tool = Cylinder(s / 2, 4 * size)
        elif op == "pocket":
            tool = Pos(0, 0, -depth / 2 + eps) * Box(s, s * rng.uniform(0.6, 1.6), depth)
        elif op == "boss":
            tool = Pos(0, 0, depth / 4 - eps) * Cylinder(s / 2, depth / 2)
        elif op == "slot":
            tool = Pos(0, 0, -depth) * extrude(SlotOverall(s * 2, s * 0.6), depth + eps)
        else:  # step: a block across the face's edge, cut down into the part
            w = float(rng.uniform(0.2, 0.45) * reach)
            tool = Pos(reach / 2, 0, -depth / 2 + eps) * Box(w, 2 * reach, depth)
        tool = frame * tool
        new = part + tool if op == "boss" else part - tool
    except Exception:
        return part
    if not new.is_valid or len(new.solids()) != 1:
        return part
    n = Plane(face).z_dir
    recipe.append(
        {
            "op": str(op),
            "normal": [round(n.X, 4), round(n.Y, 4), round(n.Z, 4)],
            "at": [round(float(u), 3), round(float(v), 3)],
            "size": round(s, 3),
            "depth": round(depth, 3),
        }
    )
    return new


def _round_edges(part, rng, delta, recipe):
    from build123d import chamfer, fillet

    edges = part.edges()
    if not edges:
        return part
    for kind in ("fillet", "chamfer"):
        k = int(rng.integers(0, min(6, len(edges)) + 1))
        if k == 0:
            continue
        pick = sorted(rng.choice(len(edges), size=k, replace=False).tolist())
        chosen = [edges[i] for i in pick]
        if kind == "fillet":
            r = float(rng.uniform(0.5, 4.0) * delta)
        else:
            r = float(rng.uniform(1.0, 4.0) * delta)
        try:
            new = fillet(chosen, r) if kind == "fillet" else chamfer(chosen, r)
        except Exception:
            continue
        if new.is_valid and len(new.solids()) == 1:
            part = new
            recipe.append({"op": kind, "edges": pick, "r": round(r, 4), "r_delta": round(r / delta, 3)})
            edges = part.edges()
    return part


def _faces_of(edge, faces):
    return [f for f in faces if any(e.is_same(edge) for e in f.edges())]


def _cut(part, rng, recipe):
    """Slices `part` by a plane of random direction that removes 10-40% of its extent along it."""
    from build123d import Box, Plane, Pos

    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    bb = part.bounding_box()
    lo, hi = np.array(tuple(bb.min)), np.array(tuple(bb.max))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    proj = corners @ n
    keep = float(rng.uniform(0.6, 0.9))
    origin = n * (proj.min() + keep * (proj.max() - proj.min()))
    big = 4 * float(np.linalg.norm(hi - lo))
    try:
        tool = Plane(origin=tuple(origin), z_dir=tuple(n)).location * Pos(0, 0, big / 2) * Box(big, big, big)
        new = part - tool
    except Exception:
        return part
    if not new.is_valid or len(new.solids()) != 1:
        return part
    recipe.append({"op": "cut", "normal": n.round(4).tolist(), "keep": round(keep, 3)})
    return new


def sharp_curves(part, delta: float, angle_deg: float = 30.0) -> list[np.ndarray]:
    """Polylines (step delta/4) along the edges whose two faces meet above `angle_deg`."""
    faces = part.faces()
    cos_t = math.cos(math.radians(angle_deg))
    out = []
    for e in part.edges():
        adj = _faces_of(e, faces)
        if len(adj) != 2 or adj[0].is_same(adj[1]):
            continue  # a seam of a periodic face, or a free edge
        n = max(2, int(math.ceil(e.length / (delta / 4))) + 1)
        ts = np.linspace(0.0, 1.0, n)
        pts = np.array([tuple(e.position_at(float(t))) for t in ts])
        # The angle in the edge's interior (the ends can be singular).
        probe = [0.25, 0.5, 0.75]
        cos = []
        for t in probe:
            p = e.position_at(t)
            try:
                n0 = adj[0].normal_at(p)
                n1 = adj[1].normal_at(p)
            except Exception:
                continue
            cos.append(n0.dot(n1))
        if cos and float(np.median(cos)) < cos_t:
            out.append(pts)
    return out


def _finish(part, seed: int, delta: float, recipe: list, angle_deg: float, tolerance: float | None) -> Part:
    """Tessellates `part` to delta/8 (or `tolerance`) and takes its sharp curves."""
    tol = tolerance if tolerance is not None else delta / 8
    verts, tris = part.tessellate(tol, 0.2)
    v = np.array([tuple(p) for p in verts], dtype=np.float64)
    t = np.array(tris, dtype=np.int64)
    curves = sharp_curves(part, delta, angle_deg)
    return Part(seed=seed, vertices=v, triangles=t, curves=curves, delta=delta, recipe=recipe)


def generate(seed: int, points: int = 30_000, angle_deg: float = 30.0, tolerance: float | None = None,
             cuts: int = 0) -> Part:
    """The part of `seed`, with delta chosen so that `points` area-uniform samples cover it;
    `cuts` > 0 slices it by 1 to `cuts` random planes after its features (0 draws nothing, so
    the parts of earlier splits stay the same)."""
    rng = np.random.default_rng(seed)
    recipe: list[dict] = []
    part, size = _base(rng, recipe)
    for _ in range(int(rng.integers(1, 5))):
        part = _feature(part, rng, size, recipe)
    if cuts > 0:
        for _ in range(int(rng.integers(1, cuts + 1))):
            part = _cut(part, rng, recipe)
    # delta of `points` uniform samples: the median nearest-neighbour distance is about
    # 0.55 / sqrt(density) for a Poisson process on a surface.
    delta = 0.55 * math.sqrt(part.area / points)
    part = _round_edges(part, rng, delta, recipe)
    return _finish(part, seed, delta, recipe, angle_deg, tolerance)


def halfpipe(seed: int, points: int = 30_000, angle_deg: float = 30.0, tolerance: float | None = None) -> Part:
    """A block with one cylindrical groove along x: the half-pipe family of thesis §3.1.5 with a
    random groove radius (2-16 delta) and rim angle (40-90 degrees, 90 = a half cylinder). The
    rims are the only sharp curves; the groove floor is smooth and curved."""
    from build123d import Box, Cylinder, Pos, Rot

    rng = np.random.default_rng(seed)
    length, width, height = 100.0, float(rng.uniform(40, 70)), float(rng.uniform(20, 30))
    area = 2 * (length * width + length * height + width * height)
    delta = 0.55 * math.sqrt(area / points)
    radius = float(rng.uniform(2, 16)) * delta
    rim = math.radians(float(rng.uniform(40, 90)))
    block = Box(length, width, height)
    axis_z = height / 2 + radius * math.cos(rim)
    groove = Pos(0, 0, axis_z) * Rot(0, 90, 0) * Cylinder(radius, length * 1.5)
    part = block - groove
    recipe = [{"op": "halfpipe", "length": length, "width": width, "height": height,
               "radius_delta": radius / delta, "rim_deg": math.degrees(rim)}]
    return _finish(part, seed, delta, recipe, angle_deg, tolerance)
