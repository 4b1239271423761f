"""Train the super-resolution image network (thesis §5.2): sparse heightmap in, dense heightmap
of the surface out, in the same tangent frame. A compact U-Net regressor (the thesis's pix2pix
generator with its widths shrunk; `--adversarial W` adds its PatchGAN term, off by default),
trained with a masked L1 loss weighted toward the middle of the map (only the middle is read
off) plus an L1 loss on the map's slopes (the new points' normals come from them). Exports ONNX, golden input/output
files and a models/manifest.json entry.

    python training/train_upsample.py --data DIR [--epochs 8] [--seed 0] [--device cpu|cuda]

DIR is written by `crease dataset upsample`. See training/README.md.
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

NAME = "upsample-unet"
VERSION = "1"


def double(cin, cout):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.SiLU(),
                         nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.SiLU())


class UNet(nn.Module):
    """Encoder-decoder with skip connections between mirrored levels (as the thesis's generator),
    3x3 convolutions with batch norm and swish, `depth` halvings. The input is split into the
    heights (h/r, 0 where empty) and the occupancy; the output is h/r + 1 everywhere."""

    def __init__(self, width=16, depth=3):
        super().__init__()
        chans = [width * 2 ** i for i in range(depth + 1)]
        self.inc = double(2, chans[0])
        self.downs = nn.ModuleList(double(a, b) for a, b in zip(chans, chans[1:]))
        self.ups = nn.ModuleList(nn.ConvTranspose2d(b, a, 2, stride=2) for a, b in zip(chans, chans[1:]))
        self.decs = nn.ModuleList(double(2 * a, a) for a in chans[:-1])
        self.out = nn.Conv2d(chans[0], 1, 1)

    def forward(self, x):
        occ = (x > 0).to(x.dtype)
        h = torch.cat([x - occ, occ], dim=1)
        skips = [self.inc(h)]
        for down in self.downs:
            skips.append(down(F.max_pool2d(skips[-1], 2)))
        y = skips.pop()
        for up, dec in zip(reversed(self.ups), reversed(self.decs)):
            y = dec(torch.cat([up(y), skips.pop()], dim=1))
        return self.out(y) + 1.0


class PatchGAN(nn.Module):
    """The thesis's pix2pix discriminator, shrunk: the sparse map and a dense map (both masked to
    where the truth has a surface) in, a logit per overlapping patch out (4x4 convolutions, two
    at stride 2 and two at stride 1: each logit's receptive field is 34 pixels wide)."""

    def __init__(self, width=16):
        super().__init__()
        c = [width, width * 2, width * 4]
        self.net = nn.Sequential(
            nn.Conv2d(2, c[0], 4, stride=2, padding=1), nn.LeakyReLU(0.2),
            nn.Conv2d(c[0], c[1], 4, stride=2, padding=1, bias=False), nn.BatchNorm2d(c[1]), nn.LeakyReLU(0.2),
            nn.Conv2d(c[1], c[2], 4, stride=1, padding=1, bias=False), nn.BatchNorm2d(c[2]), nn.LeakyReLU(0.2),
            nn.Conv2d(c[2], 1, 4, stride=1, padding=1))

    def forward(self, sparse, dense):
        return self.net(torch.cat([sparse, dense], dim=1))


def sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def augment(x, y, gen):
    """The 8 symmetries of the square (the tangent frame is arbitrary) and, for half the rows,
    the mirror through the tangent plane (h -> -h, the normal flipped): still a true pair."""
    k = int(torch.randint(0, 4, (1,), generator=gen))
    x, y = torch.rot90(x, k, (2, 3)), torch.rot90(y, k, (2, 3))
    if torch.rand(1, generator=gen) < 0.5:
        x, y = x.flip(3), y.flip(3)
    flip = (torch.rand(x.shape[0], 1, 1, 1, generator=gen) < 0.5).to(x.dtype)
    x = torch.where(x > 0, x + flip * (2 - 2 * x), x)
    y = torch.where(y > 0, y + flip * (2 - 2 * y), y)
    return x, y


def centre_weight(k):
    """Per-pixel loss weight: the middle, where points are read off, counts most."""
    c = (torch.arange(k, dtype=torch.float32) + 0.5) / k * 2 - 1
    rho2 = c[None, :] ** 2 + c[:, None] ** 2
    return (0.1 + torch.exp(-rho2 / (2 * 0.3 ** 2)))[None, None]


def losses(pred, y, w, slope_weight):
    """Masked, weighted L1 of the heights, plus L1 of the slopes (in units of r per r)."""
    valid = (y > 0).to(pred.dtype)
    wv = w * valid
    height = (wv * (pred - y).abs()).sum() / wv.sum().clamp(min=1)
    k = y.shape[-1]
    s = k / 2.0
    dxp, dxy = (pred[..., :, 1:] - pred[..., :, :-1]) * s, (y[..., :, 1:] - y[..., :, :-1]) * s
    dyp, dyy = (pred[..., 1:, :] - pred[..., :-1, :]) * s, (y[..., 1:, :] - y[..., :-1, :]) * s
    vx = wv[..., :, 1:] * valid[..., :, :-1]
    vy = wv[..., 1:, :] * valid[..., :-1, :]
    slope = ((vx * (dxp - dxy).abs()).sum() + (vy * (dyp - dyy).abs()).sum()) / (vx.sum() + vy.sum()).clamp(min=1)
    return height + slope_weight * slope, height, slope


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--name", default=NAME)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--slope-weight", type=float, default=0.1)
    ap.add_argument("--adversarial", type=float, default=0.0,
                    help="weight of a PatchGAN term against the L1 (pix2pix uses 1 against 10 x L1: 0.1); "
                         "0 trains the plain regressor")
    ap.add_argument("--rows-per-epoch", type=int, default=0, help="default: all training rows")
    ap.add_argument("--val-source", action="append", default=[],
                    help="hold out every row of this mesh (file name) for validation; repeatable")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default=os.path.join(os.path.dirname(__file__), "..", "models"))
    ap.add_argument("--log", default=os.path.join(os.path.dirname(__file__), "logs", "train_upsample.log"))
    a = ap.parse_args()

    os.makedirs(os.path.dirname(a.log), exist_ok=True)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s",
                        handlers=[logging.FileHandler(a.log), logging.StreamHandler()])
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    torch.set_num_threads(a.threads)
    meta = json.load(open(os.path.join(a.data, "meta.json")))
    x = np.load(os.path.join(a.data, "x.npy"), mmap_mode="r")
    y = np.load(os.path.join(a.data, "y.npy"), mmap_mode="r")
    n, k = x.shape[0], x.shape[-1]
    is_val = np.zeros(n, bool)
    for s in meta["sources"]:
        if s["source"] in a.val_source:
            is_val[s["first"]:s["first"] + s["rows"]] = True
    if not is_val.any():
        is_val[np.random.default_rng(a.seed).random(n) < 0.05] = True
    train, val = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    logging.info("%s: %d rows (%d train, %d val), %dx%d, dataset %s", a.data, n, len(train), len(val), k, k,
                 meta["dataset_id"])
    xval = torch.from_numpy(np.ascontiguousarray(x[val]))
    yval = torch.from_numpy(np.ascontiguousarray(y[val]))

    dev = torch.device(a.device)
    net = UNet(a.width, a.depth).to(dev)
    params = sum(p.numel() for p in net.parameters())
    per_epoch = a.rows_per_epoch or len(train)
    steps = a.epochs * max(1, per_epoch // a.batch)
    opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=steps)
    w = centre_weight(k).to(dev)
    gen = torch.Generator().manual_seed(a.seed)
    disc = d_opt = None
    if a.adversarial > 0:
        disc = PatchGAN(a.width).to(dev)
        bce = F.binary_cross_entropy_with_logits
        d_opt = torch.optim.Adam(disc.parameters(), lr=2e-4, betas=(0.5, 0.999))
        logging.info("PatchGAN width %d: %d parameters, adversarial weight %g", a.width,
                     sum(p.numel() for p in disc.parameters()), a.adversarial)
    logging.info("U-Net width %d depth %d: %d parameters; %d steps of %d", a.width, a.depth, params, steps, a.batch)

    def evaluate():
        net.eval()
        tot = np.zeros(4)
        with torch.no_grad():
            for s in range(0, len(val), 512):
                xb, yb = xval[s:s + 512].to(dev), yval[s:s + 512].to(dev)
                p = net(xb)
                _, h, sl = losses(p, yb, w, a.slope_weight)
                # Middle 1/4 of the side (what smooth mode reads): mean |error| in units of r.
                c0, c1 = 3 * k // 8, 5 * k // 8
                mid = (p - yb)[..., c0:c1, c0:c1].abs()
                valid = (yb[..., c0:c1, c0:c1] > 0)
                m = float(mid[valid].mean()) if valid.any() else 0.0
                tot += np.array([h.item(), sl.item(), m, 1.0]) * len(xb)
        net.train()
        tot /= max(1, len(val))
        return {"height_l1": tot[0], "slope_l1": tot[1], "centre_l1": tot[2]}

    best = (float("inf"), None, 0)
    for epoch in range(a.epochs):
        t0 = time.time()
        order = np.random.default_rng(a.seed + epoch).choice(train, per_epoch, replace=per_epoch > len(train))
        total = 0.0
        for s in range(0, per_epoch - a.batch + 1, a.batch):
            idx = np.sort(order[s:s + a.batch])
            xb = torch.from_numpy(np.ascontiguousarray(x[idx]))
            yb = torch.from_numpy(np.ascontiguousarray(y[idx]))
            xb, yb = augment(xb, yb, gen)
            xb, yb = xb.to(dev), yb.to(dev)
            pred = net(xb)
            loss, _, _ = losses(pred, yb, w, a.slope_weight)
            if disc is not None:
                # Both maps masked to the truth's surface: the rays' misses are not a surface.
                valid = (yb > 0).to(pred.dtype)
                real, fake = disc(xb, yb * valid), disc(xb, pred.detach() * valid)
                d_loss = 0.5 * (bce(real, torch.ones_like(real)) + bce(fake, torch.zeros_like(fake)))
                d_opt.zero_grad()
                d_loss.backward()
                d_opt.step()
                g_fake = disc(xb, pred * valid)
                loss = loss + a.adversarial * bce(g_fake, torch.ones_like(g_fake))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item()
        m = evaluate()
        logging.info("epoch %d: train loss %.5f, val height L1 %.5f, slope L1 %.4f, centre L1 %.5f (units of r), %.0f s",
                     epoch + 1, total / max(1, per_epoch // a.batch), m["height_l1"], m["slope_l1"], m["centre_l1"],
                     time.time() - t0)
        if m["centre_l1"] < best[0]:
            best = (m["centre_l1"], {kk: v.detach().clone() for kk, v in net.state_dict().items()}, epoch + 1)
    net.load_state_dict(best[1])
    logging.info("keeping epoch %d (val centre L1 %.5f)", best[2], best[0])

    net.eval().cpu()
    dev = torch.device("cpu")
    w = w.cpu()
    os.makedirs(a.models, exist_ok=True)
    onnx_path = os.path.join(a.models, a.name + ".onnx")
    torch.onnx.export(net, torch.zeros(2, 1, k, k), onnx_path, input_names=["sparse_heightmap"],
                      output_names=["dense_heightmap"],
                      dynamic_axes={"sparse_heightmap": {0: "n"}, "dense_heightmap": {0: "n"}},
                      opset_version=20, dynamo=False)
    gin = np.ascontiguousarray(xval[::max(1, len(val) // 8)][:8].numpy()).astype(np.float32)
    with torch.no_grad():
        gout = net(torch.from_numpy(gin)).numpy().astype(np.float32)
    np.save(os.path.join(a.models, a.name + ".golden.in.npy"), gin)
    np.save(os.path.join(a.models, a.name + ".golden.out.npy"), gout)
    m = evaluate()
    manifest_path = os.path.join(a.models, "manifest.json")
    manifest = json.load(open(manifest_path)) if os.path.exists(manifest_path) else {"models": []}
    manifest["models"] = [e for e in manifest["models"] if e["name"] != a.name]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = dict(meta["spec"])
    spec["meshes"] = [os.path.relpath(os.path.abspath(p), root) for p in spec["meshes"]]
    manifest["models"].append({
        "name": a.name,
        "version": VERSION,
        "file": a.name + ".onnx",
        "sha256": sha256(onnx_path),
        "bytes": os.path.getsize(onnx_path),
        "parameters": params,
        "opset": 20,
        "inputs": {"sparse_heightmap": ["n", 1, k, k]},
        "outputs": {"dense_heightmap": ["n", 1, k, k]},
        "representation": meta["contract"],
        "dataset_id": meta["dataset_id"],
        "dataset_spec": spec,
        "seed": a.seed,
        "epochs": a.epochs,
        "rows_per_epoch": per_epoch,
        "batch": a.batch,
        "lr": a.lr,
        "width": a.width,
        "depth": a.depth,
        "slope_weight": a.slope_weight,
        "adversarial": a.adversarial,
        "best_epoch": best[2],
        "val_sources": a.val_source,
        "golden": {"input": a.name + ".golden.in.npy", "output": a.name + ".golden.out.npy"},
        "metrics": {"val_height_l1": m["height_l1"], "val_slope_l1": m["slope_l1"], "val_centre_l1": m["centre_l1"]},
    })
    with open(manifest_path, "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    logging.info("wrote %s (%d parameters, %d bytes), val centre L1 %.5f r", onnx_path, params,
                 os.path.getsize(onnx_path), m["centre_l1"])


if __name__ == "__main__":
    main()
