#!/usr/bin/env python3
"""Side-by-side smoothing comparison (issue #4, thesis Table 5): Crease against MeshLab's
RIMLS and APSS (pymeshlab) and CGAL's bilateral smoothing, in one run on the same inputs.

For every mesh and noise level: sample N points area-uniformly (seeded), add Gaussian noise
of K·δ_clean along the normals, drop the normals, compute oriented PCA normals once with
`crease normals` (k = 30) and give those same normals to every method. Every method gets the
same support, 8·δ_in, where δ_in is the median nearest-neighbour distance of the noisy input
as it is (what `crease smooth --radius 8` uses). Each output is scored by `crease eval --json`
(§6.2 protocol). Writes a Markdown table to stdout and JSON rows to --json.

Usage: eval/compare_smoothing.py --crease target/release/crease --out /tmp/cmp
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

MESHES = ["cad_fandisk.obj", "cad_angle-block.stl", "cad_octagonal-pocket.stl", "cad_pump-part.obj"]
NOISE = [1.5, 3.0, 4.5]


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def load_xyz(path):
    a = np.loadtxt(path, dtype=np.float64, ndmin=2)
    return a[:, :3], (a[:, 3:6] if a.shape[1] >= 6 else None)


def save_xyz(path, pts):
    np.savetxt(path, pts[:, :3], fmt="%.7g")


def rimls_apss(pts, nrm, delta, kind):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    for _ in range(2):  # the filters crash when control and proxy meshes are the same
        m = pymeshlab.Mesh(vertex_matrix=pts, v_normals_matrix=nrm)
        m.add_vertex_custom_scalar_attribute(np.full(len(pts), delta), "radius")
        ms.add_mesh(m)
    if kind == "rimls":
        ms.compute_mls_projection_rimls(controlmesh=0, proxymesh=1, filterscale=8.0)
    else:
        ms.compute_mls_projection_apss(controlmesh=0, proxymesh=1, filterscale=8.0)
    return ms.mesh(1).vertex_matrix()


def bilateral(pts, nrm, delta, iterations=3):
    from CGAL import CGAL_Point_set_processing_3 as P
    from CGAL.CGAL_Kernel import Point_3, Vector_3
    from CGAL.CGAL_Point_set_3 import Point_set_3

    ps = Point_set_3()
    ps.add_normal_map()
    for p, n in zip(pts, nrm):
        ps.insert(Point_3(*map(float, p)), Vector_3(*map(float, n)))
    for _ in range(iterations):
        # k caps the neighbourhood; k = 0 with a radius returns NaN (see NOTES.md).
        P.bilateral_smooth_point_set(ps, 128, neighbor_radius=8.0 * delta, sharpness_angle=30.0)
    out = np.array([[p.x(), p.y(), p.z()] for p in ps.points()])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--crease", default="target/release/crease")
    ap.add_argument("--meshes", default="../shared/data/meshes")
    ap.add_argument("--out", default="/tmp/crease-compare")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--only", default=None, help="comma-separated mesh names")
    ap.add_argument("--variant", action="append", default=[],
                    help="extra Crease run, NAME=ARGS (e.g. 'crease-2pass=--iterations 2'); repeatable")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    meshes = a.only.split(",") if a.only else MESHES
    rows = []
    for mesh in meshes:
        ref = os.path.join(a.meshes, mesh)
        stem = os.path.splitext(mesh)[0]
        for k in NOISE:
            base = os.path.join(a.out, f"{stem}-{k}")
            run([a.crease, "sample", ref, "-o", base + "-gt.ply", "--points", str(a.points),
                 "--noise", str(k), "--seed", str(a.seed)])
            run([a.crease, "convert", base + "-gt.ply", base + "-in.bin", "--out-layout", "xyz"])
            run([a.crease, "normals", base + "-in.bin", "-o", base + "-n.ply"])
            run([a.crease, "convert", base + "-n.ply", base + "-n.xyz"])
            delta = json.loads(run([a.crease, "info", base + "-n.ply", "--json"]).stdout)["delta"]
            pts, nrm = load_xyz(base + "-n.xyz")
            outputs = {"noisy input": base + "-n.xyz"}
            times = {}
            for v in ["crease="] + a.variant:
                name, _, extra = v.partition("=")
                t = time.time()
                run([a.crease, "smooth", base + "-n.ply", "-o", base + f"-{name}.ply"] + extra.split())
                times[name] = time.time() - t
                outputs[name] = base + f"-{name}.ply"
            for name, fn in [("rimls", lambda: rimls_apss(pts, nrm, delta, "rimls")),
                             ("apss", lambda: rimls_apss(pts, nrm, delta, "apss")),
                             ("cgal-bilateral", lambda: bilateral(pts, nrm, delta))]:
                t = time.time()
                try:
                    res = fn()
                    times[name] = time.time() - t
                    save_xyz(base + f"-{name}.xyz", res)
                    outputs[name] = base + f"-{name}.xyz"
                except Exception as e:  # a peer failing is reported, not fatal
                    print(f"{mesh} {k}: {name} failed: {e}", file=sys.stderr)
            for name, path in outputs.items():
                r = json.loads(run([a.crease, "eval", path, "--reference", ref, "--json"]).stdout)
                row = {"mesh": stem, "noise": k, "method": name, "delta_in": delta,
                       "d2m_mean": r["d2m"]["mean"], "d2m_max": r["d2m"]["max"],
                       "hd": r["hd"], "cd": r["cd"], "seconds": times.get(name)}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    print("| mesh | noise | method | D2M mean | D2M max | HD | CD | s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = "" if r["seconds"] is None else f"{r['seconds']:.1f}"
        print(f"| {r['mesh']} | {r['noise']}δ | {r['method']} | {r['d2m_mean']:.3e} | "
              f"{r['d2m_max']:.3e} | {r['hd']:.3e} | {r['cd']:.3e} | {s} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
