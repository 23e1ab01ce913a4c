"""Warm-up samples per wall-clock minute with 1 and 2 local workers, in one run.

    .venv/bin/python benchmarks/warmup_bench.py                    # 300 samples each way
    .venv/bin/python benchmarks/warmup_bench.py --samples 60 --set mission.time_limit_s=60

Each way is ``d3arc warmup --samples K --workers W`` into a fresh folder (the same seeds, so the same
missions in the same order); the rate counts the samples stored over the command's whole wall time,
start-up included. Prints the machine beside the figures; ``--json`` adds one JSON line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import describe  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from d3arc.decision.dataset import load

    print(f"machine: {describe()}")
    rates = {}
    with tempfile.TemporaryDirectory(prefix="warmup-bench-") as tmp:
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            cmd = [sys.executable, "-m", "launcher.cli", "warmup", "-q", "--samples", str(args.samples),
                   "--workers", str(workers), "--out", str(out), *sum((["--set", o] for o in args.overrides), [])]
            t0 = time.monotonic()
            run = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            wall = time.monotonic() - t0
            if run.returncode != 0:
                raise SystemExit(f"{' '.join(cmd)} failed ({run.returncode}):\n{run.stderr[-3000:]}")
            stored = len(load(out).samples)
            rates[workers] = stored / wall * 60.0
            print(f"W={workers}: {stored} samples in {wall:.1f} s wall: {rates[workers]:.0f} samples per minute")
    print(f"W=2 / W=1: {rates[2] / rates[1]:.2f}")
    if args.json:
        print(json.dumps({"machine": describe(), "samples_per_minute": {str(k): v for k, v in rates.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
