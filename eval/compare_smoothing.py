#!/usr/bin/env python3
"""Side-by-side smoothing comparison (issue #4, thesis Table 5): Crease against MeshLab's
RIMLS and APSS (pymeshlab) and CGAL's bilateral smoothing, in one run on the same inputs.

For every mesh and noise level: sample N points area-uniformly (seeded), add Gaussian noise
of K·δ_clean along the normals, drop the normals, compute oriented PCA normals once with
`crease normals` (k = 30) and give those same normals to every method. Every method gets the
same support, 8·δ_in, where δ_in is the median nearest-neighbour distance of the noisy input
as it is (what `crease smooth --radius 8` uses). Each output is scored by `crease eval --json`
(§6.2 protocol). Writes a Markdown table to stdout and JSON rows to --json.

With `--parts DIR` (a training/cadgen split) the cases are generated parts instead, and every
output is also scored against the exact sharp curves (`crease eval --clean`): D2M in δ_clean
split by the clean sample's distance to the nearest curve, and the placed edge points' distance
to the curves and coverage of them (issue #14).

Usage: eval/compare_smoothing.py --crease target/release/crease --out /tmp/cmp
       eval/compare_smoothing.py --parts data/cad/test --limit 10 --points 30000 --noise 1.5,3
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


def score(crease, path, ref, clean):
    r = json.loads(run([crease, "eval", path, "--reference", ref, "--clean", clean, "--json"]).stdout)
    f = r["features"]
    near, mid, far = f["bins"]
    e = f["edge_points"]
    return {"d2m_mean": r["d2m"]["mean"], "d2m_max": r["d2m"]["max"], "hd": r["hd"], "cd": r["cd"],
            "delta_clean": f["delta_clean"], "all_mean": f["all"]["d2m_mean"],
            "all_max": f["all"]["d2m_max"], "near_mean": near["d2m_mean"], "near_max": near["d2m_max"],
            "near_count": near["count"], "mid_mean": mid["d2m_mean"], "far_mean": far["d2m_mean"],
            "edge_count": e["count"], "edge_mean": e["distance_mean"], "edge_max": e["distance_max"],
            "edge_coverage": e["coverage"]}


def cases(a):
    """(reference mesh, name) pairs: the repo meshes, or the first --limit parts of --parts."""
    if a.parts:
        names = sorted(f for f in os.listdir(a.parts) if f.endswith(".obj"))[: a.limit]
        return [(os.path.join(a.parts, f), os.path.splitext(f)[0]) for f in names]
    names = a.only.split(",") if a.only else MESHES
    return [(os.path.join(a.meshes, m), os.path.splitext(m)[0]) for m in names]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--crease", default="target/release/crease")
    ap.add_argument("--meshes", default="../shared/data/meshes")
    ap.add_argument("--parts", default=None,
                    help="a training/cadgen split (NAME.obj + NAME.curves.ply) instead of --meshes")
    ap.add_argument("--limit", type=int, default=10, help="parts taken from --parts, in name order")
    ap.add_argument("--out", default="/tmp/crease-compare")
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--noise", default=",".join(map(str, NOISE)), help="σ in δ_clean, comma-separated")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--only", default=None, help="comma-separated mesh names")
    ap.add_argument("--variant", action="append", default=[],
                    help="extra Crease run, NAME=ARGS (e.g. 'crease-2pass=--iterations 2'); repeatable")
    ap.add_argument("--no-default", action="store_true", help="run only the --variant Crease runs")
    ap.add_argument("--reuse", action="store_true",
                    help="keep inputs and peer outputs already in --out (same arguments) instead of rerunning them")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rows = []
    for ref, stem in cases(a):
        for k in [float(x) for x in a.noise.split(",")]:
            base = os.path.join(a.out, f"{stem}-{k}")
            if not (a.reuse and os.path.exists(base + "-n.xyz")):
                for noise, path in [(0.0, base + "-clean.ply"), (k, base + "-gt.ply")]:
                    run([a.crease, "sample", ref, "-o", path, "--points", str(a.points),
                         "--noise", str(noise), "--seed", str(a.seed)])
                run([a.crease, "convert", base + "-gt.ply", base + "-in.bin", "--out-layout", "xyz"])
                run([a.crease, "normals", base + "-in.bin", "-o", base + "-n.ply"])
                run([a.crease, "convert", base + "-n.ply", base + "-n.xyz"])
            delta = json.loads(run([a.crease, "info", base + "-n.ply", "--json"]).stdout)["delta"]
            pts, nrm = load_xyz(base + "-n.xyz")
            outputs = {"noisy input": base + "-n.xyz"}
            times = {}
            for v in ([] if a.no_default else ["crease="]) + a.variant:
                name, _, extra = v.partition("=")
                t = time.time()
                run([a.crease, "smooth", base + "-n.ply", "-o", base + f"-{name}.ply"] + extra.split())
                times[name] = time.time() - t
                outputs[name] = base + f"-{name}.ply"
            for name, fn in [("rimls", lambda: rimls_apss(pts, nrm, delta, "rimls")),
                             ("apss", lambda: rimls_apss(pts, nrm, delta, "apss")),
                             ("cgal-bilateral", lambda: bilateral(pts, nrm, delta))]:
                path = base + f"-{name}.xyz"
                if a.reuse and os.path.exists(path):
                    outputs[name] = path
                    continue
                t = time.time()
                try:
                    res = fn()
                    times[name] = time.time() - t
                    save_xyz(path, res)
                    outputs[name] = path
                except Exception as e:  # a peer failing is reported, not fatal
                    print(f"{stem} {k}: {name} failed: {e}", file=sys.stderr)
            for name, path in outputs.items():
                row = {"mesh": stem, "noise": k, "method": name, "delta_in": delta,
                       "seconds": times.get(name)}
                row.update(score(a.crease, path, ref, base + "-clean.ply"))
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    print("D2M in δ_clean: all points (mean / max), by the clean sample's distance to the nearest "
          "true sharp curve (< 2δ, 2–6δ, ≥ 6δ: means); placed edge points: count, distance to the "
          "curves (mean / max), share of curve length within 1δ.\n")
    print("| mesh | noise | method | all mean / max | < 2δ | 2–6δ | ≥ 6δ | edge pts | edge dist mean / max | cover | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = "" if r["seconds"] is None else f"{r['seconds']:.1f}"
        print(f"| {r['mesh']} | {r['noise']}δ | {r['method']} | {r['all_mean']:.3f} / {r['all_max']:.2f} | "
              f"{r['near_mean']:.3f} | {r['mid_mean']:.3f} | {r['far_mean']:.3f} | {r['edge_count']} | "
              f"{r['edge_mean']:.2f} / {r['edge_max']:.2f} | {100 * r['edge_coverage']:.0f}% | {s} |")
    print()
    print_ratios(rows)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


PEERS = ("rimls", "apss", "cgal-bilateral")


def print_ratios(rows):
    """Each Crease method against the best peer of its case: all-points mean, max, near-edge mean."""
    by_case = {}
    for r in rows:
        by_case.setdefault((r["mesh"], r["noise"]), []).append(r)
    print("| mesh | noise | method | all mean / best peer | max / best peer | < 2δ mean / best peer |")
    print("|---|---|---|---|---|---|")
    for (mesh, k), rs in by_case.items():
        peers = [r for r in rs if r["method"] in PEERS]
        if not peers:
            continue
        best = {f: min(p[f] for p in peers) for f in ("all_mean", "all_max", "near_mean")}
        for r in rs:
            if r["method"] in PEERS or r["method"] == "noisy input":
                continue
            cell = [f"{r[f] / best[f]:.2f}" if best[f] > 0 else "-" for f in ("all_mean", "all_max", "near_mean")]
            print(f"| {mesh} | {k}δ | {r['method']} | {' | '.join(cell)} |")


if __name__ == "__main__":
    main()
