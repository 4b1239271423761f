"""Edge points of `crease smooth` on a straight edge of a given dihedral angle.

Usage: python eval/edge_angles.py CREASE OUT [--angles 35,45,60,75,90] [--noise 0] [--pca] [--seed 1]

Each case is the plane z = 0 (x < 0) and a face falling away from it at the angle θ (the angle
between the two faces' normals), extruded along y, 14,000 area-uniform points (positions in δ of
the clean sample), Gaussian noise of `--noise` δ along the true normals, and the exact normals
(or, with `--pca`, normals recomputed by `crease normals`). `crease smooth` (defaults) runs on it;
the script prints the number of edge points (`edge` = 1), the share of the edge's length (away
from its ends) with an edge point within 1δ, and the edge points' mean and largest distance to
the edge in δ. Needs numpy, scipy and plyfile.
"""
import argparse, os, subprocess
import numpy as np
from plyfile import PlyData, PlyElement
from scipy.spatial import cKDTree


def case(crease, out, theta, noise, pca, seed, n=14000):
    rng = np.random.default_rng(seed)
    t, L, W = np.radians(theta), 40.0, 20.0
    k, u, y = rng.integers(0, 2, n), rng.uniform(0, W, n), rng.uniform(0, L, n)
    down, nb = np.array([np.cos(t), 0, -np.sin(t)]), np.array([np.sin(t), 0, np.cos(t)])
    P = np.where((k == 0)[:, None], np.c_[-u, y, 0 * u], u[:, None] * down + np.c_[0 * u, y, 0 * u])
    N = np.where((k == 0)[:, None], [0, 0, 1.0], nb)
    dc = np.median(cKDTree(P).query(P, 2)[0][:, 1])
    P /= dc
    Q = P + N * rng.normal(0, noise, n)[:, None]
    base = os.path.join(out, f"edge{theta:g}-{noise:g}")
    arr = np.zeros(n, dtype=[(c, "f4") for c in ("x", "y", "z", "nx", "ny", "nz")])
    for i, c in enumerate("xyz"):
        arr[c] = Q[:, i]
        arr["n" + c] = N[:, i]
    PlyData([PlyElement.describe(arr, "vertex")]).write(base + ".ply")
    src = base + ".ply"
    run = lambda *c: subprocess.run([crease, *c, "-q"], check=True)
    if pca:
        run("convert", src, base + ".bin", "--out-layout", "xyz")
        run("normals", base + ".bin", "-o", base + "-n.ply")
        src = base + "-n.ply"
    run("smooth", src, "-o", base + "-s.ply")
    v = PlyData.read(base + "-s.ply")["vertex"]
    X = np.c_[v["x"], v["y"], v["z"]][n:]
    ys = np.linspace(5, L / dc - 5, 400)
    line = np.c_[0 * ys, ys, 0 * ys]
    if not len(X):
        return f"| {theta:g}° | {noise:g}δ | 0 | 0% | – | – |"
    cover = (cKDTree(X).query(line)[0] < 1).mean()
    d = np.hypot(X[:, 0], X[:, 2])
    return f"| {theta:g}° | {noise:g}δ | {len(X)} | {100 * cover:.0f}% | {d.mean():.2f} | {d.max():.2f} |"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("crease")
    ap.add_argument("out")
    ap.add_argument("--angles", default="35,45,60,75,90")
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--pca", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    print("| angle | noise | edge points | edge within 1δ | mean distance (δ) | max (δ) |")
    print("|---|---|---|---|---|---|")
    for th in (float(x) for x in a.angles.split(",")):
        print(case(a.crease, a.out, th, a.noise, a.pca, a.seed), flush=True)


if __name__ == "__main__":
    main()
