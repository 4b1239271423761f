"""Writes a split of generated CAD parts: for each seed, the mesh (OBJ), the sharp curves (PLY
with `vertex` x y z and `edge` vertex1 vertex2 elements, the format of `crease edges`) and the
recipe (JSON); `meta.json` records the generator version, the library versions, the arguments
and every seed that failed.

Splits are disjoint seed ranges, so they never share a shape:
train = 1,000,000 + i, val = 2,000,000 + i, test = 3,000,000 + i. The `halfpipe` split
(4,000,000 + i) holds evaluation half-pipes of random groove radius and rim angle instead.
`train-cut` (5,000,000 + i) is more training data whose parts are also sliced by one or two
random planes (`cadgen.generate(cuts=2)`), for edges of every dihedral angle.

    python training/cadgen/generate.py --out DIR --split train --count 2000 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import struct
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import cadgen  # noqa: E402

SPLIT_BASE = {"train": 1_000_000, "val": 2_000_000, "test": 3_000_000, "halfpipe": 4_000_000,
              "train-cut": 5_000_000}
CUTS = {"train-cut": 2}


def write_obj(path: Path, v: np.ndarray, t: np.ndarray) -> None:
    with open(path, "w") as f:
        f.write(f"# {cadgen.GENERATOR_VERSION}\n")
        for p in v:
            f.write(f"v {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}\n")
        for a, b, c in t + 1:
            f.write(f"f {a} {b} {c}\n")


def write_curves(path: Path, curves: list[np.ndarray]) -> None:
    pts = np.concatenate(curves) if curves else np.zeros((0, 3))
    edges = []
    base = 0
    for c in curves:
        edges += [(base + i, base + i + 1) for i in range(len(c) - 1)]
        base += len(c)
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment {cadgen.GENERATOR_VERSION} sharp feature curves\n"
        f"element vertex {len(pts)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element edge {len(edges)}\nproperty int vertex1\nproperty int vertex2\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(head.encode())
        f.write(pts.astype("<f8").tobytes())
        f.write(np.array(edges, dtype="<i4").reshape(-1, 2).tobytes())


def one(job):
    out, seed, points, angle = job
    t = time.time()
    try:
        split = max((b, k) for k, b in SPLIT_BASE.items() if b <= seed)[1]
        if split == "halfpipe":
            p = cadgen.halfpipe(seed, points=points, angle_deg=angle)
        else:
            p = cadgen.generate(seed, points=points, angle_deg=angle, cuts=CUTS.get(split, 0))
    except Exception as e:  # a rare OpenCASCADE failure: recorded, not fatal
        return seed, None, repr(e)
    name = f"{seed:07d}"
    write_obj(out / f"{name}.obj", p.vertices, p.triangles)
    write_curves(out / f"{name}.curves.ply", p.curves)
    info = {
        "seed": seed,
        "delta": p.delta,
        "points": points,
        "angle_deg": angle,
        "triangles": int(len(p.triangles)),
        "curves": len(p.curves),
        "curve_length": float(sum(np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in p.curves)),
        "recipe": p.recipe,
        "digest": p.digest(),
        "seconds": round(time.time() - t, 3),
    }
    (out / f"{name}.json").write_text(json.dumps(info, indent=1))
    return seed, info, None


def _child(fn, job, conn) -> None:
    conn.send(fn(job))
    conn.close()


def run_all(fn, jobs, n_jobs: int, timeout: float):
    """Yields fn(job) (a (seed, info, error) triple, the seed at job[1]) for every job, each in its own forked process, `n_jobs` at a time. A rare
    OpenCASCADE boolean or fillet never returns; such a part is killed after `timeout` seconds and
    recorded as failed, so one shape cannot stall a split."""
    ctx = mp.get_context("fork")
    pending, running = list(jobs), {}
    while pending or running:
        while pending and len(running) < n_jobs:
            job = pending.pop(0)
            r, w = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(fn, job, w), daemon=True)
            proc.start()
            w.close()
            running[proc] = (job[1], time.time(), r)
        for proc, (seed, t0, r) in list(running.items()):
            if r.poll(0.01):
                try:
                    res = r.recv()
                except EOFError:
                    res = (seed, None, f"worker exited with {proc.exitcode}")
                proc.join()
            elif not proc.is_alive():
                proc.join()
                res = (seed, None, f"worker exited with {proc.exitcode}")
            elif time.time() - t0 > timeout:
                proc.kill()
                proc.join()
                res = (seed, None, f"timeout after {timeout:g} s")
            else:
                continue
            del running[proc]
            r.close()
            yield res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", choices=sorted(SPLIT_BASE), required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--points", type=int, default=30_000, help="samples delta is chosen for")
    ap.add_argument("--angle", type=float, default=30.0, help="sharp above this normal deviation, degrees")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a part is given up")
    a = ap.parse_args()
    out = a.out / a.split
    out.mkdir(parents=True, exist_ok=True)
    seeds = [SPLIT_BASE[a.split] + i for i in range(a.count)]
    jobs = [(out, s, a.points, a.angle) for s in seeds]
    # Import OpenCASCADE once here: each part runs in a forked child, which would otherwise
    # import it again (about 5 s a part).
    import build123d  # noqa: F401

    t = time.time()
    done, failed = [], {}
    for seed, info, err in run_all(one, jobs, a.jobs, a.timeout):
        if err:
            failed[seed] = err
        else:
            done.append(seed)
        if len(done) % 100 == 0 and done and not err:
            print(f"{len(done)}/{len(seeds)} parts, {time.time() - t:.0f} s", flush=True)
    done.sort()
    import build123d
    import OCP

    meta = {
        "generator": cadgen.GENERATOR_VERSION,
        "build123d": build123d.__version__,
        "ocp": getattr(OCP, "__version__", "unknown"),
        "split": a.split,
        "seeds": [seeds[0], seeds[-1]],
        "points": a.points,
        "angle_deg": a.angle,
        "cuts": CUTS.get(a.split, 0),
        "parts": len(done),
        "timeout_s": a.timeout,
        "failed": {str(k): v for k, v in sorted(failed.items())},
        "seconds": round(time.time() - t, 1),
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    print(json.dumps({k: v for k, v in meta.items() if k != "failed"} | {"failed": len(failed)}))


if __name__ == "__main__":
    main()
