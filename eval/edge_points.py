"""Edge points of `crease smooth` against the true sharp curves, per part and noise level.

Usage: python eval/edge_points.py CREASE DIR OUT TAG PART[,PART...]
  CREASE  the crease binary; DIR the meshes (a cadgen split: PART.obj + PART.curves.ply, or
  mesh files named with their extension, whose > 30 degree edges `crease eval` then uses);
  OUT a work folder (inputs are made once and reused); TAG names this binary's outputs.
  NOISE=0,1.5,3 (the default) picks the levels, in delta of the clean sample.

Inputs follow eval/compare_smoothing.py: 30,000 area samples, seed 1; noise along the normals,
normals recomputed by `crease normals`; the clean input is the noise-free sample with its own
normals. Prints one line per case (edge points: count, mean / max distance in delta, coverage
of the curves within 1 delta; D2M near edges and of all points) and a summary per level, and
writes OUT/summary-TAG.json.
"""
import json, os, subprocess, sys
if len(sys.argv) != 6:
    sys.exit(__doc__)
BIN, DIR, OUT, TAG = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
parts = sys.argv[5].split(",")
noises = [float(x) for x in os.environ.get("NOISE", "0,1.5,3").split(",")]
env = dict(os.environ)
def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
os.makedirs(OUT, exist_ok=True)
rows = []
for p in parts:
    ref = os.path.join(DIR, p if "." in p else p + ".obj")
    p = os.path.splitext(p)[0]
    curves = os.path.join(DIR, p + ".curves.ply")
    for k in noises:
        base = os.path.join(OUT, f"{p}-{k}")
        clean = base + "-clean.ply"
        if not os.path.exists(base + "-n.ply"):
            run([BIN, "sample", ref, "-o", clean, "--points", "30000", "--noise", "0", "--seed", "1"])
            if k > 0:
                run([BIN, "sample", ref, "-o", base + "-gt.ply", "--points", "30000", "--noise", str(k), "--seed", "1"])
                run([BIN, "convert", base + "-gt.ply", base + "-in.bin", "--out-layout", "xyz"])
                run([BIN, "normals", base + "-in.bin", "-o", base + "-n.ply"])
            else:
                run(["cp", clean, base + "-n.ply"])
        o = base + f"-{TAG}.ply"
        run([BIN, "smooth", base + "-n.ply", "-o", o, "-q"])
        r = json.loads(run([BIN, "eval", o, "--reference", ref, "--clean", clean, "--json"] + (["--curves", curves] if os.path.exists(curves) else [])))
        e = r["features"]["edge_points"]
        row = dict(part=p, noise=k, n=e["count"], mean=e["distance_mean"], max=e["distance_max"], cov=e["coverage"],
                   near=r["features"]["bins"][0]["d2m_mean"], all=r["features"]["all"]["d2m_mean"])
        rows.append(row)
        print(f"{p} {k}: n {row['n']} mean {row['mean']:.2f} max {row['max']:.1f} cov {100*row['cov']:.0f}% near {row['near']:.3f} all {row['all']:.3f}", flush=True)
for k in noises:
    rs = [r for r in rows if r["noise"] == k]
    print(f"noise {k}: avg mean {sum(r['mean'] for r in rs)/len(rs):.2f}, avg cov {100*sum(r['cov'] for r in rs)/len(rs):.1f}%, "
          f"mean<=0.3: {sum(r['mean']<=0.3 for r in rs)}/{len(rs)}, cov>=0.9: {sum(r['cov']>=0.9 for r in rs)}/{len(rs)}, max<=1.5: {sum(r['max']<=1.5 for r in rs)}/{len(rs)}")
json.dump(rows, open(os.path.join(OUT, f"summary-{TAG}.json"), "w"), indent=1)
