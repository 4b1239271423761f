#!/usr/bin/env python3
"""Soak run of `crease serve`: mixed uploads, polls, SSE follows and cancels for a few minutes,
sampling the server's resident memory and open file descriptors every 10 s.

Usage: eval/soak.py [--binary target/release/crease] [--seconds 180] [--clients 8]
Prints one line per sample and a summary: first-minute vs last-minute medians of RSS and fds.
Standard library only, so it is also how a Python client of the API behaves under load.
"""
import argparse
import json
import os
import random
import statistics
import struct
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request


def cloud(n, seed):
    """A binary PLY of n random points on a unit sphere."""
    rng = random.Random(seed)
    pts = []
    for _ in range(n):
        while True:
            x, y, z = (rng.uniform(-1, 1) for _ in range(3))
            r = (x * x + y * y + z * z) ** 0.5
            if 0.1 < r <= 1:
                break
        pts.append((x / r, y / r, z / r))
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n").encode()
    return head + b"".join(struct.pack("<3f", *p) for p in pts)


def sample(pid):
    with open(f"/proc/{pid}/status") as f:
        rss = next(int(l.split()[1]) for l in f if l.startswith("VmRSS:")) / 1024
    fds = len(os.listdir(f"/proc/{pid}/fd"))
    return rss, fds


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--binary", default="target/release/crease")
    ap.add_argument("--seconds", type=int, default=180)
    ap.add_argument("--clients", type=int, default=8)
    a = ap.parse_args()
    data = tempfile.mkdtemp(prefix="crease-soak-")
    srv = subprocess.Popen([a.binary, "serve", "--addr", "127.0.0.1:0", "--data-dir", data,
                            "--workers", "2", "--queue-capacity", "16"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    url = srv.stdout.readline().decode().split()[-1]
    bodies = [cloud(n, n) for n in (2_000, 5_000, 20_000)]
    counts = {"202": 0, "429": 0, "other": 0, "sse": 0, "cancel": 0, "poll": 0}
    lock = threading.Lock()
    stop = time.time() + a.seconds

    def count(k):
        with lock:
            counts[k] += 1

    def client(seed):
        rng = random.Random(seed)
        while time.time() < stop:
            body = rng.choice(bodies)
            pipe = rng.choice(["normals", "normals,project", "sharpness"])
            req = urllib.request.Request(f"{url}/v1/jobs?pipeline={pipe}", data=body,
                                         headers={"content-type": "application/ply"})
            try:
                job = json.load(urllib.request.urlopen(req, timeout=60))
                count("202")
            except urllib.error.HTTPError as e:
                count("429" if e.code == 429 else "other")
                time.sleep(0.5)
                continue
            except OSError:
                count("other")
                continue
            jid = job["id"]
            what = rng.random()
            try:
                if what < 0.2:
                    urllib.request.urlopen(urllib.request.Request(f"{url}/v1/jobs/{jid}", method="DELETE"), timeout=30)
                    count("cancel")
                elif what < 0.6:
                    with urllib.request.urlopen(f"{url}/v1/jobs/{jid}/events", timeout=120) as r:
                        for line in r:
                            if line.startswith(b"event: done"):
                                break
                    count("sse")
                else:
                    for _ in range(600):
                        st = json.load(urllib.request.urlopen(f"{url}/v1/jobs/{jid}", timeout=30))
                        count("poll")
                        if st["state"] in ("succeeded", "failed", "cancelled"):
                            break
                        time.sleep(0.2)
            except OSError:
                count("other")

    threads = [threading.Thread(target=client, args=(i,), daemon=True) for i in range(a.clients)]
    for t in threads:
        t.start()
    samples = []
    t0 = time.time()
    while time.time() < stop:
        time.sleep(10)
        rss, fds = sample(srv.pid)
        samples.append((time.time() - t0, rss, fds))
        print(f"t={samples[-1][0]:5.0f}s rss={rss:6.1f} MiB fds={fds}", flush=True)
    for t in threads:
        t.join(timeout=120)
    srv.terminate()
    first = [s for s in samples if s[0] <= 60]
    last = [s for s in samples if s[0] > samples[-1][0] - 60]
    med = lambda xs, i: statistics.median(x[i] for x in xs)
    print(json.dumps({
        "seconds": a.seconds, "clients": a.clients, "requests": counts,
        "rss_mib_first_minute": med(first, 1), "rss_mib_last_minute": med(last, 1),
        "fds_first_minute": med(first, 2), "fds_last_minute": med(last, 2),
    }))


if __name__ == "__main__":
    main()
