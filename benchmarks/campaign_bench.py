"""Missions per hour: the same missions one ``d3arc run`` after another, as a campaign of fresh processes
per mission (``--no-persistent-stacks``, 1 worker), and as a campaign on persistent stacks with 1 and
2 local Dask workers, in one run (so the four figures share the machine's hour).

    .venv/bin/python benchmarks/campaign_bench.py                       # 6 missions, 3 robots, 180 s
    .venv/bin/python benchmarks/campaign_bench.py --missions 2 --robots 2 --time-limit 60
    .venv/bin/python benchmarks/campaign_bench.py --missions 3 --rounds 3     # interleaved, medians

Every way runs the same seeds (0 .. M-1) and the same scenario. Prints, per way, the wall time and
missions per hour, and the ratios to one ``d3arc run`` after another; with ``--json`` one JSON line.
The detectors' shipped weights are used when present, else the seeded untrained stub of tests/e2e.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import describe  # noqa: E402


def _env(tmp: Path) -> dict[str, str]:
    from detectors.detector import weights_path

    if all(weights_path(k).is_file() for k in ("full", "quantized")):
        return dict(os.environ)
    sys.path.insert(0, str(ROOT / "tests" / "e2e"))
    from stub_weights import write_stub_weights
    folder = write_stub_weights(tmp / "weights")
    path = os.pathsep.join(p for p in (str(ROOT / "tests" / "e2e" / "stub_site"), os.environ.get("PYTHONPATH", ""))
                           if p)
    return {**os.environ, "PYTHONPATH": path, "D3ARC_TEST_WEIGHTS_DIR": str(folder)}


def _children_cpu_s() -> float:
    # Every process of a way is a descendant that its parent waited for (the roles by their launcher,
    # the stacks by their workers, the workers by the runner), so their CPU lands here.
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall s, CPU s of the command and everything it started)."""
    t0, c0 = time.monotonic(), _children_cpu_s()
    run = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({run.returncode}):\n{run.stderr[-3000:]}")
    return time.monotonic() - t0, _children_cpu_s() - c0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--missions", type=int, default=6)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=180.0, help="mission time limit, simulated seconds")
    ap.add_argument("--rounds", type=int, default=1,
                    help="run the four ways R times, alternating (A B C D A B C D ...), and report each way's "
                         "median: the machine's speed drifts within the hour")
    ap.add_argument("--json", action="store_true", help="also print one JSON line of the figures")
    args = ap.parse_args(argv)
    sets = ["--set", f"mission.robots={args.robots}", "--set", f"mission.time_limit_s={args.time_limit:g}"]
    py = [sys.executable, "-m", "launcher.cli"]
    ways = {"d3arc run, one after another": None}
    for workers, persistent in ((1, False), (1, True), (2, True)):
        ways[f"campaign, {workers} worker{'s' * (workers > 1)}, "
             + ("persistent stacks" if persistent else "a d3arc run each")] = (workers, persistent)
    walls: dict[str, list[float]] = {w: [] for w in ways}
    cpus: dict[str, list[float]] = {w: [] for w in ways}
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as tmp:
        tmp = Path(tmp)
        env = _env(tmp)
        print(f"machine: {describe()}")
        print(f"{args.missions} missions, {args.robots} robots, {args.time_limit:g} s each (seeds 0..{args.missions - 1})"
              f", {args.rounds} round(s)")
        for r in range(args.rounds):
            for way, shape in ways.items():
                if shape is None:
                    runs = [_timed([*py, "run", "-q", "--out", str(tmp / f"r{r}" / "runs" / f"s{seed}"), *sets,
                                    "--set", f"mission.seed={seed}"], env) for seed in range(args.missions)]
                    wall, cpu = sum(w for w, _ in runs), sum(c for _, c in runs)
                else:
                    workers, persistent = shape
                    wall, cpu = _timed([*py, "campaign", "-q", "--missions", str(args.missions), *sets, "--workers",
                                   str(workers), "--out", str(tmp / f"r{r}" / f"campaign-w{workers}-{persistent}"),
                                   *([] if persistent else ["--no-persistent-stacks"])], env)
                walls[way].append(wall)
                cpus[way].append(cpu)
                print(f"  round {r + 1}: {way}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    median = {w: statistics.median(t) for w, t in walls.items()}
    median_cpu = {w: statistics.median(t) for w, t in cpus.items()}
    base = median["d3arc run, one after another"]
    print(f"{'way':<48} {'wall s':>8} {'missions/h':>11} {'ratio':>6} {'CPU s/mission':>14}")
    for way, wall in median.items():
        print(f"{way:<48} {wall:>8.1f} {args.missions / wall * 3600:>11.1f} {base / wall:>6.2f} "
              f"{median_cpu[way] / args.missions:>14.1f}")
    if args.json:
        print(json.dumps({"machine": describe(), "missions": args.missions, "robots": args.robots,
                          "time_limit_s": args.time_limit, "rounds": args.rounds, "walls_s": walls, "cpu_s": cpus,
                          "missions_per_hour": {w: args.missions / t * 3600 for w, t in median.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
