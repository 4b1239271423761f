"""`crease smooth` against MeshLab RIMLS on the same 100,000-point cloud, alternating, in one run.

Usage: python eval/smoothing_speed.py CREASE [CREASE2 ...] [--mesh M] [--points 100000]
           [--noise 1.5] [--rounds 3] [--out DIR]

The cloud is issue #14's speed case: `crease sample MESH --points N --noise K --seed 1`
(default: ../shared/data/meshes/cad_fandisk.obj, 1.5δ of noise along the normals), its normals
dropped and recomputed by `crease normals` (PCA, k = 30). Each round times every given binary's
`crease smooth IN -o OUT -q` (the whole process, with /usr/bin/time's peak RSS), then MeshLab
RIMLS (`rimls_apss` of eval/compare_smoothing.py: filterscale 8 over a per-point radius of the
cloud's δ from `crease info`, the support `crease smooth` uses; timed around the filter call,
so Python's and pymeshlab's start-up are not counted). Prints one line per run and each
binary's median ratio to RIMLS. Needs numpy and pymeshlab.
"""
import argparse, json, os, statistics, subprocess, sys, time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("crease", nargs="+")
    ap.add_argument("--mesh", default="../shared/data/meshes/cad_fandisk.obj")
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--noise", type=float, default=1.5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="/tmp/crease-speed")
    a = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import compare_smoothing as cs
    os.makedirs(a.out, exist_ok=True)
    b = a.crease[0]
    base = os.path.join(a.out, f"in-{a.points}-{a.noise:g}")
    run = lambda *c: subprocess.run([*c], check=True, capture_output=True, text=True)
    if not os.path.exists(base + "-n.ply"):
        run(b, "sample", a.mesh, "-o", base + ".ply", "--points", str(a.points), "--noise", str(a.noise), "--seed", "1", "-q")
        run(b, "convert", base + ".ply", base + ".bin", "--out-layout", "xyz", "-q")
        run(b, "normals", base + ".bin", "-o", base + "-n.ply", "-q")
        run(b, "convert", base + "-n.ply", base + "-n.xyz", "-q")
    delta = json.loads(run(b, "info", base + "-n.ply", "--json").stdout)["delta"]
    pts, nrm = cs.load_xyz(base + "-n.xyz")
    times = {c: [] for c in a.crease + ["rimls"]}
    for r in range(a.rounds):
        for c in a.crease:
            res = run("/usr/bin/time", "-f", "%e %M", c, "smooth", base + "-n.ply", "-o", os.path.join(a.out, "o.ply"), "-q")
            secs, kb = res.stderr.strip().splitlines()[-1].split()
            times[c].append(float(secs))
            print(f"round {r + 1}: {c} {float(secs):.2f} s, {int(kb) / 1024:.0f} MB", flush=True)
        t = time.time()
        cs.rimls_apss(pts, nrm, delta, "rimls")
        times["rimls"].append(time.time() - t)
        print(f"round {r + 1}: RIMLS {times['rimls'][-1]:.2f} s", flush=True)
    for c in a.crease:
        ratios = [x / y for x, y in zip(times[c], times["rimls"])]
        print(f"{c}: median {statistics.median(times[c]):.2f} s, {statistics.median(ratios):.2f}× RIMLS "
              f"(rounds {min(ratios):.2f}–{max(ratios):.2f}×; δ = {delta:.4g})")


if __name__ == "__main__":
    main()
