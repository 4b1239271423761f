#!/usr/bin/env python3
"""The thesis's super-resolution protocol (§6.2, Tables 6 and 8; issue #13), side by side in
one run: Crease's three modes, CGAL edge-aware resampling (EAR) and the input alone.

For every held-out organic mesh (normalised to the unit sphere) and input size N: N Poisson-disk
points (MeshLab's VCG sampler, as in the thesis), oriented PCA normals (k = 30) from
`crease normals`, given to every method. Each method's cloud is reconstructed by screened
Poisson (MeshLab, depth 9). D2M is the mean distance of the method's points to the true mesh;
HD and CD are those of the reconstructed mesh against the true mesh (`crease eval`: samples on
both surfaces, pairs beyond 5% of the diagonal dropped, HD the larger one-way maximum, CD the
mean of the one-way means). Writes a Markdown table to stdout and the rows to --json.

Usage: eval/thesis_upsampling.py --crease target/release/crease --out /tmp/thesis-up
Needs: pip install pymeshlab cgal numpy
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

MESHES = ["organic_nicolo.obj", "organic_koala.obj", "organic_skull.obj", "organic_face.obj"]
SIZES = [5000, 2500, 625]
MODES = ["smooth", "even", "superdense"]


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True)


def unit_mesh(ms, path, out):
    """The mesh at `path` moved and scaled so its vertex mean is 0 and its farthest vertex at 1."""
    ms.load_new_mesh(path)
    m = ms.current_mesh()
    v = m.vertex_matrix()
    c = v.mean(axis=0)
    r = np.linalg.norm(v - c, axis=1).max()
    import pymeshlab

    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=(v - c) / r, face_matrix=m.face_matrix()))
    ms.save_current_mesh(out, save_vertex_normal=False)
    return ms.current_mesh_id()


def poisson_disk(ms, mesh_id, n, seed, out):
    ms.set_current_mesh(mesh_id)
    # VCG's sampler takes no seed; a fixed mesh and count give the same points every run.
    del seed
    ms.generate_sampling_poisson_disk(samplenum=n, exactnumflag=True)
    pts = ms.current_mesh().vertex_matrix()
    np.savetxt(out, pts, fmt="%.8g")
    return len(pts)


def load_ply(path):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    m = ms.current_mesh()
    return m.vertex_matrix(), m.vertex_normal_matrix()


def save_ply(path, pts, nrm):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts, v_normals_matrix=nrm))
    ms.save_current_mesh(path, save_vertex_normal=True, binary=True)


def ear(pts, nrm, count):
    from CGAL import CGAL_Point_set_processing_3 as P
    from CGAL.CGAL_Kernel import Point_3, Vector_3
    from CGAL.CGAL_Point_set_3 import Point_set_3

    ps = Point_set_3()
    ps.add_normal_map()
    for p, n in zip(pts, nrm):
        ps.insert(Point_3(*map(float, p)), Vector_3(*map(float, n)))
    # CGAL's example settings: sharpness angle 25°, edge sensitivity 0, neighbour radius of a
    # few average spacings; number_of_output_points counts the whole output.
    spacing = P.compute_average_spacing(ps, 6)
    P.edge_aware_upsample_point_set(ps, sharpness_angle=25.0, edge_sensitivity=0.0,
                                    neighbor_radius=3.0 * spacing, number_of_output_points=count)
    out = np.array([[p.x(), p.y(), p.z()] for p in ps.points()])
    nm = ps.normal_map()
    normals = np.array([[nm.get(i).x(), nm.get(i).y(), nm.get(i).z()] for i in ps.indices()])
    return out, normals


def reconstruct(cloud, out):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(cloud)
    ms.generate_surface_reconstruction_screened_poisson(depth=9)
    ms.save_current_mesh(out, save_vertex_normal=False)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--crease", default="target/release/crease")
    ap.add_argument("--meshes", default="../shared/data/meshes")
    ap.add_argument("--out", default="/tmp/crease-thesis-up")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--only", default=None, help="comma-separated mesh file names")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--no-ear", action="store_true")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    import pymeshlab

    os.makedirs(a.out, exist_ok=True)
    meshes = a.only.split(",") if a.only else MESHES
    rows = []
    for mesh in meshes:
        stem = os.path.splitext(mesh)[0]
        ms = pymeshlab.MeshSet()
        gt = os.path.join(a.out, f"{stem}-gt.ply")
        gid = unit_mesh(ms, os.path.join(a.meshes, mesh), gt)
        for n in map(int, a.sizes.split(",")):
            base = os.path.join(a.out, f"{stem}-{n}")
            poisson_disk(ms, gid, n, 0, base + "-in.xyz")
            run([a.crease, "normals", base + "-in.xyz", "-o", base + "-input.ply", "-q"])
            clouds, times = {"input": base + "-input.ply"}, {}
            for mode in a.modes.split(","):
                t = time.time()
                run([a.crease, "upsample", base + "-input.ply", "-o", base + f"-{mode}.ply",
                     "--mode", mode, "-q"])
                times[mode] = time.time() - t
                clouds[mode] = base + f"-{mode}.ply"
            if not a.no_ear:
                try:
                    pts, nrm = load_ply(base + "-input.ply")
                    t = time.time()
                    up, un = ear(pts, nrm, 16 * len(pts))
                    times["cgal-ear"] = time.time() - t
                    save_ply(base + "-cgal-ear.ply", up, un)
                    clouds["cgal-ear"] = base + "-cgal-ear.ply"
                except Exception as e:  # a peer failing is reported, not fatal
                    print(f"{mesh} {n}: cgal-ear failed: {e}", file=sys.stderr)
            for name, cloud in clouds.items():
                rec = base + f"-{name}-poisson.ply"
                reconstruct(cloud, rec)
                pe = json.loads(run([a.crease, "eval", cloud, "--reference", gt, "--json",
                                     "-q"]).stdout)
                me = json.loads(run([a.crease, "eval", rec, "--reference", gt, "--json",
                                     "-q"]).stdout)
                row = {"mesh": stem, "points": n, "method": name,
                       "output_points": len(load_ply(cloud)[0]),
                       "d2m": pe["d2m"]["mean"], "hd": me["hd"], "cd": me["cd"],
                       "seconds": times.get(name)}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    print("| points | method | D2M | HD | CD | CD / input's | meshes |")
    print("|---|---|---|---|---|---|---|")
    sizes = sorted({r["points"] for r in rows}, reverse=True)
    names = list(dict.fromkeys(r["method"] for r in rows))
    for n in sizes:
        base = [r for r in rows if r["points"] == n and r["method"] == "input"]
        base_cd = np.mean([r["cd"] for r in base]) if base else float("nan")
        for name in names:
            sel = [r for r in rows if r["points"] == n and r["method"] == name]
            if not sel:
                continue
            m = {k: float(np.mean([r[k] for r in sel])) for k in ("d2m", "hd", "cd")}
            print(f"| {n} | {name} | {m['d2m']:.3e} | {m['hd']:.3e} | {m['cd']:.3e} | "
                  f"{m['cd'] / base_cd:.3f} | {len(sel)} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
