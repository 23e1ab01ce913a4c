"""Wall time of a whole mission through ``d3arc run`` and its ratio to simulated time.

    .venv/bin/python benchmarks/mission_bench.py                     # 3 robots, 180 s time limit
    .venv/bin/python benchmarks/mission_bench.py --robots 2 --time-limit 60 --set d3arc.eta_cfa=0.45

Prints the wall time from the first process start to the last exit, the part the mission clock ran
(from flight-sim's log: every participant joined -> clock stopped), the simulated mission duration and
the ratios, and the CPU seconds each role used (sampled from /proc for the role's process group). It
also adds up the work that stays whatever the roles' scheduling and messaging between them (the CPU of
flight-sim's physics thread: flight dynamics, control, LiDAR and the autopilots' own MAVLink streams;
of the onboard CNNs; of the camera worker; from the roles' logs) and says what that alone allows on
this machine's cores. The detectors' shipped weights are used when
present, else the seeded untrained stub of tests/e2e (same network, same cost).
"""

from __future__ import annotations

import argparse
import io
import os
import re
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_by_group() -> dict[int, float]:
    """CPU seconds (user + system) of every process group, from one pass over /proc (a pass per role
    would make the sampler itself a load on the machine it measures)."""
    total: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        pgrp = int(fields[2])                 # field 5 (pgrp), counted after the command name
        total[pgrp] = total.get(pgrp, 0.0) + (int(fields[11]) + int(fields[12])) / CLK_TCK   # utime + stime
    return total


def onboard_cnn_usage(logs: Path) -> tuple[int, float]:
    """(windows, CPU seconds) of the agents' onboard CNNs, from each agent's last log line about them."""
    windows, cpu = 0, 0.0
    for path in sorted(logs.glob("uav-agent-*.log")):
        found = re.findall(r"onboard CNN: (\d+) windows \([^)]*\), ([\d.]+) s CPU", path.read_text(errors="replace"))
        if found:
            windows += int(found[-1][0])
            cpu += float(found[-1][1])
    return windows, cpu


def clock_span(log_text: str) -> tuple[float | None, float | None]:
    """(wall seconds the mission clock ran, mission time it reached) from flight-sim's log."""
    m = re.search(r"mission clock stopped at ([\d.]+) s after ([\d.]+) s wall", log_text)
    return (float(m.group(2)), float(m.group(1))) if m else (None, None)


def stamp(log_text: str, pattern: str) -> float | None:
    for line in log_text.splitlines():
        if pattern in line:
            try:
                return datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()
            except ValueError:
                return None
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=180.0, help="mission time limit, simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--out", default=None, help="mission folder (default: a temporary one)")
    ap.add_argument("--wall-limit", type=float, default=900.0)
    ap.add_argument("--no-prefork", dest="prefork", action="store_false",
                    help="start the RC and the agents as fresh interpreters (d3arc run --no-prefork)")
    ap.add_argument("--stack", action="store_true",
                    help="run the mission as a campaign worker's persistent stack does (launcher/stack.py): every "
                         "role forked from one launcher that imported everything, after one unmeasured mission on it")
    args = ap.parse_args(argv)

    from launcher.mission import MissionRun
    from d3arc.config import load
    from detectors.detector import weights_path

    # ch-rbs unless --set says otherwise: the strategy every figure in benchmarks/README.md was taken with.
    overrides = ["mission.strategy=ch-rbs", f"mission.robots={args.robots}", f"mission.time_limit_s={args.time_limit:g}",
                 f"mission.seed={args.seed}", *args.overrides]
    config = load(None, overrides)
    tmp = tempfile.TemporaryDirectory(prefix="mission-bench-")
    out = Path(args.out) if args.out else Path(tmp.name) / "mission"
    env = {}
    if all(weights_path(k).is_file() for k in ("full", "quantized")):
        weights = "shipped (detectors/weights)"
    else:
        sys.path.insert(0, str(ROOT / "tests" / "e2e"))
        from stub_weights import write_stub_weights
        folder = write_stub_weights(Path(tmp.name) / "weights")
        env = {"PYTHONPATH": os.pathsep.join(p for p in (str(ROOT / "tests" / "e2e" / "stub_site"),
                                                         os.environ.get("PYTHONPATH", "")) if p),
               "D3ARC_TEST_WEIGHTS_DIR": str(folder)}
        weights = "untrained stub (no shipped weights)"

    progress = io.StringIO()
    launcher = None
    if args.stack:
        from launcher.stack import stack_launcher

        # Warmed as a campaign worker's stack is (its imports, the CNNs, numba's kernels, the world).
        launcher = stack_launcher(env)
        # The stack's first mission pays for nothing the later ones do not, but the page cache is warm after it.
        MissionRun(config, Path(tmp.name) / "first", wall_limit_s=args.wall_limit, env=env, stdout=progress,
                   stderr=progress, launcher=launcher).run()
    run = MissionRun(config, out, wall_limit_s=args.wall_limit, env=env, stdout=progress, stderr=progress,
                     prefork=args.prefork, launcher=launcher)
    cpu: dict[str, float] = {}
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            groups = cpu_by_group()
            for role in run.roles:
                if role.process is not None and role.process.poll() is None:
                    cpu[role.name] = max(cpu.get(role.name, 0.0), groups.get(role.process.pid, 0.0))
            launcher = run.supervisor.launcher if run.supervisor is not None else None
            if launcher is not None:
                # The imports the forked roles did not have to do (launcher.prefork).
                cpu["role-launcher"] = max(cpu.get("role-launcher", 0.0), groups.get(launcher.pid, 0.0))
            done.wait(0.5)

    sampler = threading.Thread(target=sample, daemon=True)
    wall0 = time.time()
    sampler.start()
    status = run.run()
    wall = time.time() - wall0
    done.set()
    sampler.join(2)

    sim_log = (out / "logs" / "flight-sim.log").read_text(errors="replace") if (out / "logs").is_dir() else ""
    clock_wall, clock_t = clock_span(sim_log)
    joined = stamp(sim_log, "every participant joined")
    s = run.summary or {}
    dur = s.get("mission_duration_s") or 0.0
    if launcher is not None:
        launcher.close()
    print(f"mission: {args.robots} robots, time limit {args.time_limit:g} s, seed {args.seed}, strategy "
          f"{config.mission.strategy}, weights {weights}; exit status {status}, end {s.get('end_reason')}"
          + (" (on a persistent stack)" if args.stack else ""))
    print(f"  wall, first start to last exit      {wall:7.1f} s")
    if joined:
        print(f"  start-up (until every role joined)  {joined - wall0:7.1f} s")
    if clock_wall:
        print(f"  mission clock running                {clock_wall:7.1f} s wall for {clock_t:.1f} s simulated "
              f"({clock_t / clock_wall:.1f}x real time)")
    print(f"  mission duration (summary)           {dur:7.1f} s simulated -> {dur / wall:.1f}x real time over the "
          f"whole wall time")
    print(f"  timesteps {s.get('timesteps')}, tasks {sum(r.get('tasks', 0) for r in (s.get('robots') or {}).values())}"
          f", offloads {sum(r.get('offloads', 0) for r in (s.get('robots') or {}).values())}")
    m = re.search(r"(\d+) steps, physics ([\d.]+) s wall \(([\d.]+) s CPU\), ([\d.]+) s wall waiting for requests; "
                  r"(\d+) frames rendered in ([\d.]+) s wall \(([\d.]+) s CPU\)", sim_log)
    if m:
        print(f"  flight-sim: {m.group(1)} grants, physics {m.group(2)} s wall ({m.group(3)} s CPU), {m.group(4)} s "
              f"waiting for requests, {m.group(5)} frames rendered in {m.group(6)} s wall ({m.group(7)} s CPU)")
    cnn_windows, cnn_cpu = onboard_cnn_usage(out / "logs")
    if cnn_windows:
        print(f"  onboard CNNs (all agents): {cnn_windows} windows, {cnn_cpu:.1f} s CPU")
    print("  CPU seconds per role: " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(cpu.items())))
    if m and clock_t:
        # Work that stays whatever the roles' scheduling and the messaging between them: the vehicles'
        # simulation (with their autopilots' MAVLink streams), the CNNs on every frame, the rendering of
        # those frames. On this machine's cores it alone bounds the clock.
        floor = float(m.group(3)) + cnn_cpu + float(m.group(7))
        cores = os.cpu_count() or 1
        least = floor / cores
        whole = f"; with this run's start-up, at most {dur / (least + joined - wall0):.1f}x over the whole wall time" \
            if joined and dur else ""
        print(f"  physics thread + onboard CNNs + rendering: {floor:.1f} s CPU; on {cores} cores the mission clock "
              f"needs at least {least:.1f} s wall for them alone (at most {clock_t / least:.1f}x real time){whole}")
    target = 20.0
    ratio = dur / wall if wall else 0.0
    print(f"  target >= {target:g}x real time: {'met' if ratio >= target else 'NOT met'} ({ratio:.1f}x)")
    return 0 if status == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
