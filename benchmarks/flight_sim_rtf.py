"""Real-time factor and peak memory of flight-sim, free-running with MAVLink streaming on.

    .venv/bin/python benchmarks/flight_sim_rtf.py                 # 1 and 4 vehicles, 60 s each
    .venv/bin/python benchmarks/flight_sim_rtf.py --vehicles 1 2 4 8 --seconds 120

Each case runs in its own process (so peak memory is that case's): the scenario's world, N vehicles
armed and flying a square at the cruise speed (physics, control, navigator, LiDAR casts, every default
telemetry stream packed and sent over UDP, tlogs written), as fast as the CPU allows. Prints simulated
seconds per wall second (RTF) and the process's peak resident memory. Targets from the issue on the
2-core machine: >= 50x for 1 vehicle, >= 15x for 4.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALT = 45.0   # m above home: over the forest canopy around the base stations
sys.path.insert(0, str(ROOT))


def one_case(n: int, seconds: float, base_port: int, lidar: bool = True, hover: bool = False) -> dict:
    from d3arc.config import Config
    from flight_sim.autopilot import flavour as F
    from flight_sim.sim import Ports, Simulation

    tmp = tempfile.mkdtemp(prefix="fs_bench_")
    t_build = time.perf_counter()
    sim = Simulation(Config(), n, "px4", ports=Ports(base_port, base_port + 40, 0, 0), tlog_dir=tmp)
    build_s = time.perf_counter() - t_build
    if not lidar:                             # diagnosis only: what the world's ray casts cost
        for v in sim.vehicles:
            v.lidar = None
    sim.step_until(1.5)                      # estimator warm-up
    for v in sim.vehicles:
        v.params.set("MIS_TAKEOFF_ALT", ALT)
        v.commander.arm(sim.t, False)
        v.commander.set_mode(F.TAKEOFF, sim.t)
    sim.step_until(sim.t + 30.0)
    corners = [(40, 0), (40, 40), (0, 40), (0, 0)]
    corner = [0] * n          # each vehicle flies its own square round its own home, 3 m above the last

    def fly_square(s):
        for i, v in enumerate(s.vehicles):
            if v.commander.mode == F.HOLD and v.navigator.phase in ("", "reposition"):
                x, y, z = v.position()
                hx, hy, hz = v.home
                tx, ty = hx + corners[corner[i] % 4][0], hy + corners[corner[i] % 4][1]
                if math.hypot(tx - x, ty - y) < 1.0 or v.navigator.phase == "":
                    if math.hypot(tx - x, ty - y) < 1.0:
                        corner[i] += 1
                        tx, ty = hx + corners[corner[i] % 4][0], hy + corners[corner[i] % 4][1]
                    v.navigator.reposition(tx, ty, hz + ALT + 3.0 * i, math.nan, math.nan)

    t0_sim, t0, c0 = sim.t, time.perf_counter(), time.process_time()
    sim.run(speed=0.0, duration=seconds, on_tick=None if hover else fly_square)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    out = {
        "vehicles": n, "sim_s": sim.t - t0_sim, "wall_s": wall, "rtf": (sim.t - t0_sim) / wall,
        "rtf_cpu": (sim.t - t0_sim) / max(cpu, 1e-9),
        "world_build_s": build_s,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "crashed": sum(v.commander.crashed for v in sim.vehicles),
        "packets_sent": sum(ep.mav.total_packets_sent for ep in sim.endpoints),
        "crash_reasons": [t for v in sim.vehicles for _, t in v.statustexts if "Crash" in t],
    }
    sim.close()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int, nargs="+", default=[1, 4])
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per case")
    p.add_argument("--base-port", type=int, default=34540, help="away from 14540 so no live client hears it")
    p.add_argument("--no-lidar", action="store_true", help="diagnosis: skip the LiDAR ray casts")
    p.add_argument("--hover", action="store_true", help="hover in place instead of flying the square "
                                                        "(as a D3ARC robot does while it senses)")
    p.add_argument("--case", type=int, default=None, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.case is not None:
        print(json.dumps(one_case(a.case, a.seconds, a.base_port, not a.no_lidar, a.hover)))
        return 0
    print(f"flight-sim RTF benchmark: {a.seconds:g} simulated s per case, free-running, MAVLink streaming on"
          + (", LiDAR casts OFF (diagnosis)" if a.no_lidar else "") + (", hovering" if a.hover else ", flying a 40 m square"))
    print("RTF = simulated s per wall s; RTF/cpu = per s of this process's CPU time (what an unloaded core gives)")
    print(f"{'vehicles':>8} {'RTF':>8} {'RTF/cpu':>8} {'sim s':>7} {'wall s':>7} {'peak RSS MiB':>13} {'pkts/sim s':>11} "
          f"{'crashed':>7}")
    for n in a.vehicles:
        r = subprocess.run([sys.executable, __file__, "--case", str(n), "--seconds", str(a.seconds),
                            "--base-port", str(a.base_port)] + (["--no-lidar"] if a.no_lidar else []) + (["--hover"] if a.hover else []), capture_output=True, text=True, cwd=ROOT)
        if r.returncode != 0:
            print(f"{n:>8} failed:\n{r.stderr[-2000:]}")
            continue
        d = json.loads(r.stdout.strip().splitlines()[-1])
        print(f"{d['vehicles']:>8} {d['rtf']:>7.1f}x {d['rtf_cpu']:>7.1f}x {d['sim_s']:>7.1f} {d['wall_s']:>7.2f} {d['peak_rss_mib']:>13.0f} "
              f"{d['packets_sent'] / (d['sim_s'] + 31.5):>11.0f} {d['crashed']:>7}")
        for why in d['crash_reasons']:
            print(f"{'':>8} crash: {why}")
    print("targets (2-core machine): >= 50x with 1 vehicle, >= 15x with 4")
    print(f"load average now: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
