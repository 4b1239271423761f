"""Checks of the generator's geometry: `python -m unittest training/cadgen/test_cadgen.py`."""

import math
import sys
import unittest
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import cadgen  # noqa: E402


def length(c):
    return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())


class Geometry(unittest.TestCase):
    def test_a_box_has_twelve_sharp_edges_of_its_perimeter(self):
        from build123d import Box

        b = Box(10, 20, 30)
        curves = cadgen.sharp_curves(b, delta=0.5)
        self.assertEqual(len(curves), 12)
        self.assertAlmostEqual(sum(map(length, curves)), 4 * (10 + 20 + 30), places=6)

    def test_fillet_borders_are_not_sharp_and_the_arcs_they_meet_are(self):
        from build123d import Axis, Box, fillet

        b = fillet(Box(10, 20, 30).edges().filter_by(Axis.Z), 2.0)
        curves = cadgen.sharp_curves(b, delta=0.5)
        # 8 shortened straight edges and 8 quarter arcs, top and bottom; nothing vertical.
        self.assertEqual(len(curves), 16)
        for c in curves:
            self.assertTrue(np.all(np.abs(c[:, 2]) > 14.9), "a vertical or tangent edge was called sharp")
        arcs = sum(1 for c in curves if abs(length(c) - math.pi) < 0.01)
        self.assertEqual(arcs, 8)

    def test_a_cylinder_seam_is_not_sharp(self):
        from build123d import Cylinder

        curves = cadgen.sharp_curves(Cylinder(5, 10), delta=0.5)
        self.assertEqual(len(curves), 2)
        for c in curves:
            self.assertAlmostEqual(length(c), 2 * math.pi * 5, delta=0.01)

    def test_a_shallow_crease_is_below_the_threshold(self):
        from build123d import Polygon, extrude, make_face

        # A 20-degree kink between two faces of a prism: sharp at 15 degrees, not at 30.
        a = math.radians(20)
        pts = [(0, 0), (10, 0), (10 + 10 * math.cos(a), 10 * math.sin(a)), (20, 10), (0, 10)]
        p = extrude(make_face(Polygon(*pts, align=None)), 5)
        n30 = len(cadgen.sharp_curves(p, delta=0.5, angle_deg=30))
        n15 = len(cadgen.sharp_curves(p, delta=0.5, angle_deg=15))
        self.assertEqual(n15, n30 + 1)

    def test_the_same_seed_gives_the_same_part_and_different_seeds_do_not(self):
        a, b, c = cadgen.generate(11), cadgen.generate(11), cadgen.generate(12)
        self.assertEqual(a.digest(), b.digest())
        self.assertNotEqual(a.digest(), c.digest())
        self.assertEqual(a.recipe, b.recipe)

    def test_a_cut_slices_the_part_at_an_oblique_angle(self):
        from build123d import Box, GeomType

        recipe = []
        p = cadgen._cut(Box(40, 40, 40), np.random.default_rng(3), recipe)
        self.assertEqual([r["op"] for r in recipe], ["cut"])
        self.assertLess(p.volume, 0.95 * 40**3)
        oblique = [f for f in p.faces() if f.geom_type == GeomType.PLANE
                   and max(abs(c) for c in tuple(f.normal_at())) < 0.99]
        self.assertEqual(len(oblique), 1)
        # Its edges meet the box faces at angles other than 90 degrees, and are sharp.
        self.assertGreater(len(cadgen.sharp_curves(p, delta=0.5)), 12 - 3)

    def test_cuts_change_only_the_splits_that_ask_for_them(self):
        plain, cut = cadgen.generate(5_000_001), cadgen.generate(5_000_001, cuts=2)
        self.assertNotIn("cut", [r["op"] for r in plain.recipe])
        self.assertIn("cut", [r["op"] for r in cut.recipe])

    def test_features_land_on_many_faces_not_only_the_top(self):
        normals = set()
        for seed in range(12):
            for r in cadgen.generate(seed).recipe:
                if "normal" in r:
                    normals.add(tuple(round(x) for x in r["normal"]))
        self.assertGreaterEqual(len(normals), 3, normals)

    def test_curve_points_lie_on_the_mesh_surface(self):
        p = cadgen.generate(5)
        v, t = p.vertices, p.triangles
        tri = v[t]
        pts = np.concatenate(p.curves)[::7]
        # Distance to the nearest triangle's plane, among triangles whose box holds the point.
        # Chords of curved edges sit up to the tessellation tolerance (delta/8) inside the arc.
        m = p.delta / 4
        lo, hi = tri.min(axis=1) - m, tri.max(axis=1) + m
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
        for q in pts:
            inside = np.all((q >= lo) & (q <= hi), axis=1)
            self.assertTrue(inside.any(), f"{q} is off the mesh")
            d = np.abs(((q - tri[inside, 0]) * n[inside]).sum(axis=1)).min()
            self.assertLess(d, p.delta / 4)


class HalfPipes(unittest.TestCase):
    def test_a_half_pipe_has_two_straight_rims_besides_the_block_edges(self):
        p = cadgen.halfpipe(4_000_003)
        r = p.recipe[0]
        self.assertTrue(2 <= r["radius_delta"] <= 16 and 40 <= r["rim_deg"] <= 90)
        # The block's edges (the top ones cut by the groove), the arcs where the groove meets
        # the end faces, and the two rims.
        lengths = sorted(length(c) for c in p.curves)
        rims = [c for c in p.curves if abs(length(c) - r["length"]) < 1e-6 and
                np.allclose(c[:, 1], c[0, 1]) and abs(c[0, 1]) < r["width"] / 2 - 1e-6 and
                np.allclose(c[:, 2], r["height"] / 2)]
        self.assertEqual(len(rims), 2, lengths)


def _slow_on_two(job):
    import time as _t

    if job[1] == 2:
        _t.sleep(30)
    return job[1], {"seed": job[1]}, None


class Runner(unittest.TestCase):
    def test_a_part_that_never_returns_is_killed_and_the_rest_finish(self):
        import generate

        jobs = [(None, s) for s in range(5)]
        got = {seed: err for seed, _, err in generate.run_all(_slow_on_two, jobs, 2, timeout=1.0)}
        self.assertEqual(sorted(got), [0, 1, 2, 3, 4])
        self.assertIn("timeout", got[2])
        self.assertTrue(all(got[s] is None for s in (0, 1, 3, 4)))


if __name__ == "__main__":
    unittest.main()
