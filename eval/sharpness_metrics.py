#!/usr/bin/env python3
"""Sharpness-field metrics of clouds that carry both `sharpness` and `sharpness_gt` (binary
little-endian PLY as crease writes them; standard library and numpy only).

Per cloud: recall and false-positive rate at s >= 0.75 (a point is sharp when within 1 delta
of a curve, gt >= 0.75), RMSE of min(d, 4 delta) in delta (= 4 * RMS(s - gt)), and the SSE
ratio sum (s - gt)^2 / sum gt^2. Prints one JSON line per cloud and the mean over clouds.

    .venv-cad/bin/python eval/sharpness_metrics.py OUT/*.s.ply   (any Python with numpy)
"""

import json
import sys

import numpy as np

TYPES = {"float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8", "uchar": "u1",
         "uint8": "u1", "char": "i1", "int8": "i1", "short": "<i2", "ushort": "<u2", "int": "<i4",
         "int32": "<i4", "uint": "<u4", "uint32": "<u4"}


def read_vertices(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise SystemExit(f"{path}: expected a binary little-endian PLY")
    props, count, in_vertex = [], 0, False
    for ln in lines:
        w = ln.split()
        if w[:2] == ["element", "vertex"]:
            count, in_vertex = int(w[2]), True
        elif w[:1] == ["element"]:
            in_vertex = False
        elif in_vertex and w[:1] == ["property"]:
            props.append((w[2], TYPES[w[1]]))
    return np.frombuffer(data, dtype=np.dtype(props), count=count, offset=end)


def metrics(path):
    v = read_vertices(path)
    s = np.clip(v["sharpness"].astype(np.float64), 0, 1)
    gt = v["sharpness_gt"].astype(np.float64)
    sharp, pred = gt >= 0.75, s >= 0.75
    return {
        "cloud": path,
        "points": int(len(s)),
        "sharp_points": int(sharp.sum()),
        "recall": float(pred[sharp].mean()) if sharp.any() else None,
        "fpr": float(pred[~sharp].mean()) if (~sharp).any() else None,
        "rmse_delta": float(4 * np.sqrt(np.mean((s - gt) ** 2))),
        "sse_ratio": float(((s - gt) ** 2).sum() / (gt**2).sum()) if (gt > 0).any() else None,
    }


def main():
    rows = [metrics(p) for p in sys.argv[1:]]
    for r in rows:
        print(json.dumps(r))
    mean = {}
    for k in ("recall", "fpr", "rmse_delta", "sse_ratio"):
        vals = [r[k] for r in rows if r[k] is not None]
        mean[k] = round(float(np.mean(vals)), 4) if vals else None
    print(json.dumps({"clouds": len(rows), "mean_over_clouds": mean}))


if __name__ == "__main__":
    main()
