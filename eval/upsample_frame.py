#!/usr/bin/env python3
"""Where an upsampled cloud's PU-GAN CD goes through the re-normalisation (issue #13).

Reads the clouds `crease eval-upsample --dump DIR --method MODEL --method floor` wrote
(MESH.METHOD.xN.ply, in the mesh's unit-sphere coordinates) and, for each mesh, prints:
  - the centroid error of the floor, of the input (the first POINTS points of the model's
    cloud) and of the model's output, against the area centroid of 10^6 samples of the mesh;
  - the largest radius from the centroid of each;
  - CD (x1e-3) of the output against the floor, with the output normalised by its own
    centre and scale, by the floor's, and by each mixed pair (the floor standing in for the
    truth).

Usage: python eval/upsample_frame.py DIR MESH_DIR [--method upsample-unet] [--factor 4]
       [--points 2048]
Needs: pip install numpy scipy trimesh plyfile pillow
"""

import argparse
import glob
import os

import numpy as np
import trimesh
from plyfile import PlyData
from scipy.spatial import cKDTree


def load(path):
    v = PlyData.read(path)["vertex"]
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


def cd(p, t):
    return (cKDTree(t).query(p)[0] ** 2).mean() + (cKDTree(p).query(t)[0] ** 2).mean()


def radius(p):
    return np.linalg.norm(p - p.mean(0), axis=1).max()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dump")
    ap.add_argument("mesh_dir")
    ap.add_argument("--method", default="upsample-unet")
    ap.add_argument("--factor", type=int, default=4)
    ap.add_argument("--points", type=int, default=2048)
    a = ap.parse_args()
    tail = f".floor.x{a.factor}.ply"
    for f in sorted(glob.glob(os.path.join(a.dump, "*" + tail))):
        name = os.path.basename(f)[: -len(tail)]
        mesh = trimesh.load(os.path.join(a.mesh_dir, name), force="mesh", process=False)
        v = mesh.vertices
        c = v.mean(0)
        mesh.vertices = (v - c) / np.linalg.norm(v - c, axis=1).max()
        area, _ = trimesh.sample.sample_surface(mesh, 1_000_000, seed=0)
        ac = area.mean(0)
        floor = load(f)
        out = load(f[: -len(tail)] + f".{a.method}.x{a.factor}.ply")
        inp = out[: a.points]
        err = [np.linalg.norm(x.mean(0) - ac) for x in (floor, inp, out)]
        rad = [np.linalg.norm(area - ac, axis=1).max()] + [radius(x) for x in (floor, inp, out)]
        ct, rt = floor.mean(0), radius(floor)
        cp, rp = out.mean(0), radius(out)
        t = (floor - ct) / rt
        scores = [1e3 * cd((out - c0) / r0, t) for c0, r0 in ((cp, rp), (ct, rt), (cp, rt), (ct, rp))]
        print(
            f"{name}: centroid error floor {err[0]:.4f} input {err[1]:.4f} output {err[2]:.4f}; "
            f"radius true {rad[0]:.4f} floor {rad[1]:.4f} input {rad[2]:.4f} output {rad[3]:.4f}; "
            "CD vs floor: own frame {:.3f}, floor's {:.3f}, own centre + floor's scale {:.3f}, "
            "floor's centre + own scale {:.3f}".format(*scores)
        )


if __name__ == "__main__":
    main()
