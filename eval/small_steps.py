"""Feature-aware smoothing on small steps: how the near-edge error grows as a step gets lower.

Usage: python eval/small_steps.py CREASE OUT [--noise 1.5] [--heights 4,6,8,12,20] [--seed 1] [--peers]

Each case is a straight step, a floor y = 0 (x in [0, W]), a wall x = 0 (y in [0, h]) and a top
y = h (x in [-W, 0]), extruded along z, sampled uniformly at random (about 3,500 points; δ is
their mean nearest-neighbour distance), with Gaussian noise of `--noise` δ along the true
normals. `crease normals` then `crease smooth` (defaults) run on it, and the script prints the
mean distance to the true step (in δ) of the points whose clean sample lies within 2δ of the
concave edge (floor meets wall) and of the convex edge (wall meets top), with the share above
1.2δ, for the noisy input and the smoothed output. Needs numpy, scipy and plyfile; `--peers`
also runs MeshLab RIMLS and APSS (pymeshlab) and CGAL bilateral on the same points and normals,
as eval/compare_smoothing.py does.
"""
import argparse, os, subprocess, sys
import numpy as np
from plyfile import PlyData, PlyElement
from scipy.spatial import cKDTree


def step_cloud(h_delta, noise, seed):
    rng = np.random.default_rng(seed)
    d0 = 0.1
    W, L, h = 25 * d0, 200 * d0, h_delta * d0
    lens = np.array([W, h, W])
    n = int(lens.sum() * L / (d0 ** 2 * 3.2))
    k = rng.choice(3, n, p=lens / lens.sum())
    s, z = rng.uniform(0, 1, n) * lens[k], rng.uniform(0, L, n)
    P = np.where((k == 0)[:, None], np.c_[s, 0 * s, z],
                 np.where((k == 1)[:, None], np.c_[0 * s, s, z], np.c_[-s, 0 * s + h, z]))
    N = np.where((k == 1)[:, None], [1.0, 0, 0], [0, 1.0, 0])
    dc = np.mean(cKDTree(P).query(P, 2)[0][:, 1])
    Q = P + N * rng.normal(0, noise * dc, n)[:, None]
    return P, Q, dc, h, W, L


def distance(P, h, W):
    x, y = P[:, 0], P[:, 1]

    def seg(ax, ay, bx, by):
        vx, vy = bx - ax, by - ay
        t = np.clip(((x - ax) * vx + (y - ay) * vy) / (vx * vx + vy * vy), 0, 1)
        return np.hypot(x - ax - t * vx, y - ay - t * vy)
    return np.minimum.reduce([seg(0, 0, W, 0), seg(0, 0, 0, h), seg(-W, h, 0, h)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("crease")
    ap.add_argument("out")
    ap.add_argument("--noise", type=float, default=1.5)
    ap.add_argument("--heights", default="4,6,8,12,20")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peers", action="store_true")
    a = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import compare_smoothing as cs
    os.makedirs(a.out, exist_ok=True)
    print(f"| step height (δ) | cloud | concave edge: mean, > 1.2δ | convex edge: mean, > 1.2δ |")
    print("|---|---|---|---|")
    for hd in [float(v) for v in a.heights.split(",")]:
        P, Q, dc, h, W, L = step_cloud(hd, a.noise, a.seed)
        base = os.path.join(a.out, f"step{hd:g}")
        arr = np.zeros(len(Q), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
        arr["x"], arr["y"], arr["z"] = Q.T
        PlyData([PlyElement.describe(arr, "vertex")]).write(base + ".ply")
        run = lambda *c: subprocess.run([a.crease, *c, "-q"], check=True)
        run("normals", base + ".ply", "-o", base + "-n.ply")
        run("smooth", base + "-n.ply", "-o", base + "-s.ply")
        inner = (P[:, 2] > 8 * dc) & (P[:, 2] < L - 8 * dc) & (np.abs(P[:, 0]) < W - 8 * dc)
        concave = inner & (np.hypot(P[:, 0], P[:, 1]) < 2 * dc)
        convex = inner & (np.hypot(P[:, 0], P[:, 1] - h) < 2 * dc)
        v = PlyData.read(base + "-n.ply")["vertex"]
        pts = np.c_[v["x"], v["y"], v["z"]].astype(float)
        nrm = np.c_[v["nx"], v["ny"], v["nz"]].astype(float)
        outs = [("noisy input", pts)]
        v = PlyData.read(base + "-s.ply")["vertex"]
        outs.append(("crease smooth", np.c_[v["x"], v["y"], v["z"]].astype(float)[: len(P)]))
        if a.peers:
            delta = float(np.median(cKDTree(pts).query(pts, 2)[0][:, 1]))
            outs.append(("RIMLS", cs.rimls_apss(pts, nrm, delta, "rimls")))
            outs.append(("APSS", cs.rimls_apss(pts, nrm, delta, "apss")))
            outs.append(("CGAL bilateral", cs.bilateral(pts, nrm, delta)))
        for name, X in outs:
            d = distance(X, h, W) / dc
            cells = [f"{d[m].mean():.3f}, {np.mean(d[m] > 1.2):.2f}" for m in (concave, convex)]
            print(f"| {h / dc:.1f} | {name} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
