"""Train a sharpness CNN, export ONNX plus golden input/output files, and update
models/manifest.json. The network follows the dataset's representation:

- heightmap: the CNN with a spatial transformer on Cartesian heightmaps (thesis §3.2.2.2, Fig. 16);
- normal-angles, radial-heightmap: the plain CNN of Fig. 10 on the 30x30 radial grid (§3.1.4,
  §3.2.1), with batch norm after every convolution, padding that wraps around the spokes, and
  random cyclic shifts of the spokes in training unless the rings are sorted.

    python training/train.py --data DIR [--epochs 6] [--seed 0] [--device cpu|cuda]

DIR is written by `crease dataset sharpness --representation R`. See training/README.md.
"""

import argparse
import hashlib
import json
import logging
import os
import time

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

NAME = "sharpness-hm-stn"
VERSION = "1"


def block(cin, cout):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(cout), nn.SiLU())


class Net(nn.Module):
    """Strided conv + batch norm + swish; the localization net mirrors it with 8 kernels."""

    def __init__(self, size=64, width=16):
        super().__init__()
        self.loc = nn.Sequential(block(1, 8), block(8, 8), block(8, 8), block(8, 8), nn.Flatten(),
                                 nn.Linear(8 * (size // 16) ** 2, 32), nn.SiLU(), nn.Linear(32, 6))
        nn.init.zeros_(self.loc[-1].weight)
        with torch.no_grad():
            self.loc[-1].bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        self.body = nn.Sequential(block(1, width), block(width, 2 * width), block(2 * width, 2 * width),
                                  block(2 * width, 4 * width), nn.Flatten(),
                                  nn.Linear(4 * width * (size // 16) ** 2, 64), nn.SiLU(), nn.Linear(64, 1))

    def forward(self, x):
        theta = self.loc(x).view(-1, 2, 3)
        grid = F.affine_grid(theta, list(x.shape), align_corners=False)
        x = F.grid_sample(x, grid, align_corners=False, padding_mode="zeros")
        return self.body(x)


class RadialNet(nn.Module):
    """Fig. 10 CNN for k rings x k spokes: 3x3 convolutions (the first at full size, then three
    strided), batch norm and ReLU, then two dense layers. Spokes are cyclic, so the padding wraps
    around them; rings are not, so it is zero there."""

    def __init__(self, size=30, width=16):
        super().__init__()
        chans = [1, width, 2 * width, 4 * width, 4 * width]
        self.convs = nn.ModuleList(nn.Conv2d(a, b, 3, stride=1 if i == 0 else 2, padding=(1, 0), bias=False)
                                   for i, (a, b) in enumerate(zip(chans, chans[1:])))
        self.norms = nn.ModuleList(nn.BatchNorm2d(b) for b in chans[1:])
        side = size
        for _ in range(3):
            side = (side - 1) // 2 + 1
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(chans[-1] * side * side, 64), nn.ReLU(), nn.Linear(64, 1))

    def forward(self, x):
        for conv, norm in zip(self.convs, self.norms):
            x = torch.cat([x[..., -1:], x, x[..., :1]], dim=-1)
            x = F.relu(norm(conv(x)))
        return self.head(x)


class Rows:
    """Rows of several datasets as one array; `rows[idx]` gathers sorted indices in order."""

    def __init__(self, parts):
        self.parts = parts
        self.starts = np.cumsum([0] + [len(p) for p in parts])
        self.shape = (int(self.starts[-1]),) + parts[0].shape[1:]

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, idx):
        idx = np.asarray(idx)
        which = np.searchsorted(self.starts, idx, side="right") - 1
        return np.concatenate([self.parts[j][idx[which == j] - self.starts[j]] for j in np.unique(which)])


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--name", default=NAME, help="model name in models/manifest.json and its file stem")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--weight-decay", type=float, default=1e-3)
    ap.add_argument("--val-source", action="append", default=[],
                    help="hold out every row of this source (e.g. cad_round.stl) for validation; "
                         "repeatable. Without it, 5%% of the rows at random")
    ap.add_argument("--extra-data", action="append", default=[],
                    help="more training rows from this dataset (same representation); repeatable")
    ap.add_argument("--val-data", help="validation rows from this dataset (a split of other shapes) "
                                       "instead of rows of --data")
    ap.add_argument("--pos-weight", type=float, default=2.0,
                    help="how much more often rows with s > 0 are drawn")
    ap.add_argument("--loss", choices=["mse", "l1"], default="mse",
                    help="mse: the conditional mean of s; l1: its median, so s >= 0.75 (d < 1 delta) "
                         "exactly where the net finds d < 1 delta more likely than not")
    ap.add_argument("--flip-heights", type=float, default=0.0,
                    help="share of heightmap rows mirrored through the tangent plane (h -> -h): "
                         "a valley becomes a ridge with the same distance to the edge")
    ap.add_argument("--width", type=int, default=16, help="channels of the first convolution")
    ap.add_argument("--rows-per-epoch", type=int, default=0,
                    help="rows drawn per epoch (default: as many as training rows)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default=os.path.join(os.path.dirname(__file__), "..", "models"))
    ap.add_argument("--log", default=os.path.join(os.path.dirname(__file__), "logs", "train.log"))
    a = ap.parse_args()

    os.makedirs(os.path.dirname(a.log), exist_ok=True)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s",
                        handlers=[logging.FileHandler(a.log), logging.StreamHandler()])
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    torch.set_num_threads(a.threads)

    meta = json.load(open(os.path.join(a.data, "meta.json")))
    x = np.load(os.path.join(a.data, "x.npy"), mmap_mode="r")
    y = np.load(os.path.join(a.data, "y.npy")).astype(np.float32)
    extra = []
    for d in a.extra_data:
        em = json.load(open(os.path.join(d, "meta.json")))
        if em["contract"] != meta["contract"]:
            raise SystemExit(f"--extra-data {d}: its representation differs from {a.data}'s")
        extra.append(em)
    if extra:
        x = Rows([x] + [np.load(os.path.join(d, "x.npy"), mmap_mode="r") for d in a.extra_data])
        y = np.concatenate([y] + [np.load(os.path.join(d, "y.npy")).astype(np.float32) for d in a.extra_data])
    n, _, k, _ = x.shape
    rep = meta.get("representation", "heightmap")
    radial = rep != "heightmap"
    roll = radial and not meta["contract"].get("sorted", False)
    rng = np.random.default_rng(a.seed)
    if a.val_data:
        vmeta = json.load(open(os.path.join(a.val_data, "meta.json")))
        if vmeta["contract"] != meta["contract"]:
            raise SystemExit(f"--val-data {a.val_data}: its representation differs from {a.data}'s")
        xval = np.load(os.path.join(a.val_data, "x.npy"), mmap_mode="r")
        yval = np.load(os.path.join(a.val_data, "y.npy")).astype(np.float32)
        val, train = np.arange(len(yval)), rng.permutation(n)
    elif a.val_source:
        # Whole held-out shapes measure generalisation; random rows share clouds with training.
        held = np.zeros(n, dtype=bool)
        names = {src["source"] for src in meta["sources"]}
        for name in a.val_source:
            if name not in names:
                raise SystemExit(f"--val-source {name}: not a source of {a.data}; sources: {sorted(names)}")
        for src in meta["sources"]:
            if src["source"] in a.val_source:
                held[src["first"]:src["first"] + src["rows"]] = True
        val, train = np.flatnonzero(held), rng.permutation(np.flatnonzero(~held))
    else:
        order = rng.permutation(n)
        val, train = np.sort(order[:max(1, n // 20)]), order[max(1, n // 20):]
    if not a.val_data:
        xval, yval = x, y
    n_val = len(val)
    # Rows near features are rarer; draw them more often.
    w = np.where(y[train] > 0, a.pos_weight, 1.0)
    w /= w.sum()
    logging.info("data %s: %d rows (%d val), %.1f%% with s>0, dataset %s, device %s",
                 a.data, n, n_val, 100 * (y > 0).mean(), meta["dataset_id"], a.device)

    dev = torch.device(a.device)
    net = (RadialNet(size=k, width=a.width) if radial else Net(size=k, width=a.width)).to(dev)
    params = sum(p.numel() for p in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=a.weight_decay)
    per_epoch = a.rows_per_epoch or len(train)
    steps = a.epochs * (per_epoch // a.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=steps)
    xv = torch.from_numpy(np.ascontiguousarray(xval[val])).to(dev)
    yv = torch.from_numpy(yval[val]).to(dev)
    loss_fn = F.l1_loss if a.loss == "l1" else F.mse_loss

    def evaluate():
        net.eval()
        with torch.no_grad():
            p = torch.cat([net(xv[i:i + 512]).squeeze(1) for i in range(0, n_val, 512)])
        net.train()
        p = p.clamp(0, 1)
        # Squared error on rows away from features (false positives) vs near them.
        neg = yv == 0
        fp = float(((p - yv) ** 2)[neg].sum()) / n_val
        # DEF-style detection at s >= 0.75, i.e. d < 1 delta.
        hit, true = p >= 0.75, yv >= 0.75
        recall = float((hit & true).sum()) / max(1, int(true.sum()))
        fpr = float((hit & ~true).sum()) / max(1, int((~true).sum()))
        return {"mse": float(F.mse_loss(p, yv)), "l1": float(F.l1_loss(p, yv)), "zero": float((yv ** 2).mean()),
                "fp": fp, "recall": recall, "fpr": fpr}

    t0 = time.time()
    best = (float("inf"), None, 0)
    for epoch in range(a.epochs):
        picks = rng.choice(train, size=per_epoch, p=w)
        total = 0.0
        for b in range(per_epoch // a.batch):
            idx = np.sort(picks[b * a.batch:(b + 1) * a.batch])
            xb = np.ascontiguousarray(x[idx])
            if roll:
                # Rotation invariance: cyclic shifts of the spokes (§3.1.4).
                shift = rng.integers(0, k, size=len(idx))
                cols = (np.arange(k)[None, :] + shift[:, None]) % k
                xb = np.take_along_axis(xb, cols[:, None, None, :].repeat(k, axis=2), axis=3)
            if a.flip_heights > 0 and not radial:
                # Sharpness does not depend on which side is out; occupied pixels hold h/r + 1.
                flip = rng.random(len(idx)) < a.flip_heights
                xb = xb.copy()
                xb[flip] = np.where(xb[flip] > 0, 2.0 - xb[flip], 0.0)
            xb = torch.from_numpy(xb).to(dev)
            yb = torch.from_numpy(y[idx]).to(dev)
            loss = loss_fn(net(xb).squeeze(1), yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item()
        m = evaluate()
        logging.info("epoch %d: train loss %.5f, val MSE %.5f (all-zero %.5f, of it on s=0 rows %.5f), "
                     "val L1 %.5f, recall %.3f at FPR %.4f, %.0f s",
                     epoch + 1, total / max(1, per_epoch // a.batch), m["mse"], m["zero"], m["fp"],
                     m["l1"], m["recall"], m["fpr"], time.time() - t0)
        if m[a.loss] < best[0]:
            best = (m[a.loss], {k: v.detach().clone() for k, v in net.state_dict().items()}, epoch + 1)
    # Early stopping: keep the epoch with the lowest validation loss.
    net.load_state_dict(best[1])
    logging.info("keeping epoch %d (val %s %.5f)", best[2], a.loss, best[0])

    net.eval().cpu()
    os.makedirs(a.models, exist_ok=True)
    onnx_path = os.path.join(a.models, a.name + ".onnx")
    dummy = torch.zeros(2, 1, k, k)
    in_name = rep.replace("-", "_")
    torch.onnx.export(net, dummy, onnx_path, input_names=[in_name], output_names=["sharpness"],
                      dynamic_axes={in_name: {0: "n"}, "sharpness": {0: "n"}}, opset_version=20, dynamo=False)
    # Golden rows: 16 validation rows spread over the held-out set.
    gin = np.ascontiguousarray(xval[val[::max(1, n_val // 16)][:16]]).astype(np.float32)
    with torch.no_grad():
        gout = net(torch.from_numpy(gin)).numpy().astype(np.float32)
    np.save(os.path.join(a.models, a.name + ".golden.in.npy"), gin)
    np.save(os.path.join(a.models, a.name + ".golden.out.npy"), gout)

    manifest_path = os.path.join(a.models, "manifest.json")
    manifest = json.load(open(manifest_path)) if os.path.exists(manifest_path) else {"models": []}
    manifest["models"] = [m for m in manifest["models"] if m["name"] != a.name]
    m = evaluate()
    mse, zero = m["mse"], m["zero"]
    manifest["models"].append({
        "name": a.name,
        "version": VERSION,
        "file": a.name + ".onnx",
        "sha256": sha256(onnx_path),
        "bytes": os.path.getsize(onnx_path),
        "parameters": params,
        "opset": 20,
        "inputs": {in_name: ["n", 1, k, k]},
        "outputs": {"sharpness": ["n", 1]},
        "representation": dict(meta["contract"], name=rep),
        "dataset_id": meta["dataset_id"],
        "dataset_spec": repo_relative_spec(meta["spec"]),
        "extra_datasets": [{"dataset_id": em["dataset_id"], "dataset_spec": repo_relative_spec(em["spec"])}
                           for em in extra],
        "seed": a.seed,
        "epochs": a.epochs,
        "rows_per_epoch": per_epoch,
        "batch": a.batch,
        "lr": a.lr,
        "best_epoch": best[2],
        "weight_decay": a.weight_decay,
        "val_sources": a.val_source,
        "pos_weight": a.pos_weight,
        "flip_heights": a.flip_heights,
        "loss": a.loss,
        "width": a.width,
        "val_dataset_id": vmeta["dataset_id"] if a.val_data else None,
        "golden": {"input": a.name + ".golden.in.npy", "output": a.name + ".golden.out.npy"},
        "metrics": {"val_mse": mse, "val_mse_all_zero": zero, "val_l1": m["l1"],
                    "val_recall": m["recall"], "val_fpr": m["fpr"]},
    })
    with open(manifest_path, "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    logging.info("wrote %s (%d parameters, %d bytes), val MSE %.5f vs all-zero %.5f",
                 onnx_path, params, os.path.getsize(onnx_path), mse, zero)


def repo_relative_spec(spec):
    """The dataset spec with mesh paths relative to the repository, so the manifest names no machine."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = dict(spec)
    meshes = [os.path.abspath(m) for m in spec.get("meshes", [])]
    if len(meshes) > 20:
        # A generated split (--mesh-dir): name the folders and their parts, not every file.
        dirs = {}
        for m in meshes:
            dirs.setdefault(os.path.dirname(m), []).append(os.path.basename(m))
        out["meshes"] = []
        out["mesh_dirs"] = [{"dir": os.path.relpath(d, root) if d.startswith(root) else d,
                             "parts": len(v), "first": min(v), "last": max(v)}
                            for d, v in sorted(dirs.items())]
    else:
        out["meshes"] = [os.path.relpath(m, root) for m in meshes]
    return out


if __name__ == "__main__":
    main()
