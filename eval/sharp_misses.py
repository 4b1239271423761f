#!/usr/bin/env python3
"""Where a sharpness field misses: recall at the truly sharp points (s_gt >= 0.75) of dumped
clouds, split by the dihedral angle of the nearest feature curve and by the distance to the
nearest curve end or corner.

    crease eval-sharpness --parts DIR --model M --noise 0 --dump DUMP
    python eval/sharp_misses.py DIR DUMP 0

DIR holds the generated parts (NAME.obj, NAME.curves.ply); DUMP the clouds `--dump` wrote
(NAME.nNOISE.ply with `sharpness_gt` and one `s_*` field). The angle at a sharp point is the
largest angle between the mesh's face normals within 0.7 δ of the nearest curve vertex (600,000
area samples per mesh, seed 0). Counts are pooled over all sharp points of all parts, so the
overall recall weights parts by their sharp points (`eval-sharpness` averages parts).
Needs numpy, scipy and plyfile.
"""
import os
import sys

import numpy as np
from plyfile import PlyData
from scipy.spatial import cKDTree

def read_obj(path):
    v, t = [], []
    for line in open(path):
        if line.startswith("v "):
            v.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            t.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.array(v), np.array(t)


def part_rows(parts_dir, dump, noise, name, rng):
    d = PlyData.read(f"{dump}/{name}.n{noise}.ply")["vertex"]
    field = [k.name for k in d.properties if k.name.startswith("s_")][0]
    pos = np.stack([d[c] for c in "xyz"], 1).astype(np.float64)
    gt, s = d["sharpness_gt"], d[field]
    v, t = read_obj(f"{parts_dir}/{name}.obj")
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    fn = np.cross(b - a, c - a)
    area = np.linalg.norm(fn, axis=1)
    fn /= np.maximum(area, 1e-300)[:, None]
    k = 600_000
    fi = rng.choice(len(t), k, p=area / area.sum())
    u, w = rng.random(k), rng.random(k)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    samples = a[fi] + u[:, None] * (b[fi] - a[fi]) + w[:, None] * (c[fi] - a[fi])
    curves = PlyData.read(f"{parts_dir}/{name}.curves.ply")
    cv = np.stack([curves["vertex"][c] for c in "xyz"], 1)
    e = np.stack([curves["edge"]["vertex1"], curves["edge"]["vertex2"]], 1)
    ends = cv[np.bincount(e.ravel(), minlength=len(cv)) != 2]
    delta = cKDTree(pos).query(pos, k=2)[0][:, 1].mean()
    sharp = np.where(gt >= 0.75)[0]
    _, ci = cKDTree(cv).query(pos[sharp])
    angle = np.zeros(len(sharp))
    for j, nb in enumerate(cKDTree(samples).query_ball_point(cv[ci], 0.7 * delta)):
        n = fn[fi[nb]]
        if len(n) > 1:
            angle[j] = np.degrees(np.arccos(np.clip((n @ n.T).min(), -1, 1)))
    if len(ends):
        to_end = cKDTree(ends).query(pos[sharp])[0] / delta
    else:
        to_end = np.full(len(sharp), np.inf)
    return np.stack([s[sharp] >= 0.75, angle, to_end], 1)


def table(title, key, bins, hit):
    print(f"\n| {title} | share of sharp points | recall | share of misses |\n|---|---|---|---|")
    misses = max(1, (~hit).sum())
    for lo, hi in bins:
        m = (key >= lo) & (key < hi)
        if m.any():
            label = f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"≥ {lo:g}"
            print(f"| {label} | {m.mean():.3f} | {hit[m].mean():.3f} | {(m & ~hit).sum() / misses:.3f} |")


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    parts_dir, dump, noise = sys.argv[1:4]
    names = sys.argv[4:] or sorted({f.split(".")[0] for f in os.listdir(dump) if f.endswith(f".n{noise}.ply")})
    rng = np.random.default_rng(0)
    rows = np.concatenate([part_rows(parts_dir, dump, noise, n, rng) for n in names])
    hit, angle, to_end = rows[:, 0].astype(bool), rows[:, 1], rows[:, 2]
    print(f"{len(names)} parts, {len(rows)} sharp points, recall {hit.mean():.3f} (pooled)")
    table("dihedral angle (°)", angle, [(0, 30), (30, 40), (40, 50), (50, 70), (70, 100), (100, 181)], hit)
    table("to a curve end (δ)", to_end, [(0, 2), (2, 4), (4, 8), (8, np.inf)], hit)


if __name__ == "__main__":
    main()
