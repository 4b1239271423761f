#!/usr/bin/env python3
"""Ratios of Crease smoothing runs to the best peer of each case, from the JSON that
eval/compare_smoothing.py writes (--json), several runs side by side (issue #14's targets).

Usage: eval/smoothing_ratios.py RUN.json:METHOD [RUN.json:METHOD ...]

Each argument names a JSON file and the method row in it to score (`crease`, or a --variant
name). The peers (rimls, apss, cgal-bilateral) are read from the same file. Prints per case the
near-edge (< 2δ) mean, all-points mean and max D2M as ratios to the best peer, with the placed
edge points' mean distance and coverage, then per noise level: the mean and worst ratios and
how many cases meet ≤ 0.6 (1.5δ) / ≤ 0.85 (3δ) near edges and max ≤ the best peer's.
"""
import json
import sys

PEERS = ("rimls", "apss", "cgal-bilateral")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    cols = []
    for arg in sys.argv[1:]:
        path, _, method = arg.rpartition(":")
        by = {}
        for row in json.load(open(path)):
            by.setdefault((row["mesh"], row["noise"]), {})[row["method"]] = row
        cols.append((method, by))
    keys = sorted(cols[0][1])
    print("| case | " + " | ".join(f"{m}: near / all / max, edge pts mean, cover" for m, _ in cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    per = [[] for _ in cols]
    for k in keys:
        cells = [f"{k[0]} {k[1]}δ"]
        for c, (method, by) in enumerate(cols):
            v = by[k]
            r = v[method]
            best = {f: min(v[p][f] for p in PEERS if p in v) for f in ("near_mean", "all_mean", "all_max")}
            t = (r["near_mean"] / best["near_mean"], r["all_mean"] / best["all_mean"],
                 r["all_max"] / best["all_max"], r["edge_mean"], r["edge_coverage"])
            per[c].append((k[1],) + t)
            cells.append(f"{t[0]:.3f} / {t[1]:.3f} / {t[2]:.2f}, {t[3]:.2f}δ, {100 * t[4]:.0f}%")
        print("| " + " | ".join(cells) + " |")
    print()
    for c, (method, _) in enumerate(cols):
        for noise in sorted({x[0] for x in per[c]}):
            s = [x for x in per[c] if x[0] == noise]
            n = len(s)
            lim = 0.6 if noise <= 1.5 else 0.85
            print(f"{method} {noise}δ: near mean {sum(x[1] for x in s) / n:.3f}, worst {max(x[1] for x in s):.3f} "
                  f"(≤ {lim}: {sum(x[1] <= lim for x in s)}/{n}); all {sum(x[2] for x in s) / n:.3f}, "
                  f"worst {max(x[2] for x in s):.3f}; max ≤ best peer: {sum(x[3] <= 1 for x in s)}/{n}, "
                  f"mean ratio {sum(x[3] for x in s) / n:.2f}; edge points {sum(x[4] for x in s) / n:.2f}δ, "
                  f"cover {100 * sum(x[5] for x in s) / n:.1f}%")


if __name__ == "__main__":
    main()
