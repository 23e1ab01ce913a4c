"""Latency of the shipped detectors on one core: one frame, a 33-frame window, and batch sizes between.

    .venv/bin/python benchmarks/detector_bench.py [--weights DIR] [--threads 1] [--repeats 30] [--json]

Frames are random BGR at the camera's rendering size; the network's cost does not depend on content.
Prints a table (or one JSON line) with median and 90th-percentile milliseconds per call.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

import detectors
from detectors.evaluate import WINDOW, time_predict


def bench(det, frames, repeats: int) -> tuple[float, float]:
    ts = time_predict(det, frames, repeats)
    return float(np.median(ts)), float(np.percentile(ts, 90))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--batches", default=f"1,8,{WINDOW},64")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dets = {k: detectors.load(k, args.weights) for k in detectors.KINDS}
    spec = dets["full"].spec
    rng = np.random.default_rng(0)
    rows = {}
    for n in map(int, args.batches.split(",")):
        frames = rng.integers(0, 256, (n, spec.input_height, spec.input_width, 3), dtype=np.uint8)
        rows[n] = {k: bench(d, frames, args.repeats) for k, d in dets.items()}
    if args.json:
        print(json.dumps({"threads": args.threads, "input": [spec.input_width, spec.input_height],
                          "ms": {n: {k: {"median": m, "p90": p} for k, (m, p) in r.items()}
                                 for n, r in rows.items()}}))
        return 0
    print(f"input {spec.input_width}x{spec.input_height}, {args.threads} thread(s), median (p90) ms per call")
    print(f"{'batch':>6}{'full':>18}{'quantized':>18}{'q/f':>7}")
    for n, r in rows.items():
        (fm, fp), (qm, qp) = r["full"], r["quantized"]
        print(f"{n:6d}{fm:10.2f} ({fp:5.1f}){qm:10.2f} ({qp:5.1f}){qm / fm:7.2f}")
    for k, d in dets.items():
        print(f"{k}: {d.params} params, {d.gflops:.4f} GFLOPs per frame (FlopCounterMode on the float graph)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
