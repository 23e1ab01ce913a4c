"""The roles of one mission as they would be typed in separate terminals: their command lines and the
environment ``d3arc run`` adds to its own."""

from __future__ import annotations

import sys
from pathlib import Path

from launcher.supervisor import Role


def role_commands(config, scenario: Path, out: Path, ports: dict[str, int], *, models: str, flavour: str,
                  rc_position: tuple[float, float, float], spawn: str | None = None, verbose: bool = False,
                  python: str = sys.executable) -> list[Role]:
    """flight-sim, rc-station and one uav-agent per robot, as they would be typed in separate terminals
    (each with ``-v`` when ``verbose``: debug logs)."""
    n = config.mission.robots
    common = ["--scenario", str(scenario), "--zenoh-port", str(ports["zenoh"]), *(["-v"] if verbose else [])]
    sim = Role("flight-sim", [python, "-m", "flight_sim.cli", "--lockstep", "--vehicles", str(n), *common,
                              "--flavour", flavour, "--base-port", str(ports["base"]),
                              "--listen-port", str(ports["listen"]), "--gcs-port", "0", "--tlog-dir", str(out),
                              *(["--spawn", spawn] if spawn else [])])
    # The RC and the agents load the CNNs (torch): they may be forked from a launcher that imported it
    # once. flight-sim needs no torch and starts on its own at once.
    rc = Role("rc-station", [python, "-m", "rc_station.cli", *common, "--out", str(out), "--models", models],
              preloaded=True)
    xyz = ",".join(f"{c:.3f}" for c in rc_position)
    agents = [Role(f"uav-agent-{i}", [python, "-m", "uav_agent.cli", "--id", str(i), *common, "--flavour", flavour,
                                      "--autopilot", f"udpin://127.0.0.1:{ports['base'] + i}",
                                      "--sysid", str(i + 1), f"--rc-position={xyz}", "--models", models],
                   essential=False, preloaded=True)
              for i in range(n)]
    return [sim, rc, *agents]


def base_station_of(config) -> tuple[float, float, float]:
    """Where the RC stands (the world's drawn base-station site), for the agents' distance and rate."""
    from flight_sim.world import World

    return tuple(float(c) for c in World.from_config(config).base_station[:3])


# glibc's malloc gives every large block back to the kernel when it is freed (a block over its mmap
# threshold, a heap top over its trim threshold), and the next allocation of that size faults the
# zeroed pages in again: a CNN window's activations (5-15 MB a layer) cost ~33 ms of system time per
# window that way (2 x 10 windows in one thread: 0.71-0.82 s of system time, 0.09-0.11 s with these;
# in a 3-robot mission an agent's CNN thread 0.43 -> 0.11 s). Larger thresholds keep that memory in
# the process for the next window; an environment that sets them itself wins.
MALLOC_TUNING = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(128 << 20),
                 "MALLOC_TOP_PAD_": str(64 << 20)}


def role_environment(extra: dict[str, str]) -> dict[str, str]:
    """What the roles' environment adds to d3arc run's own: one CNN thread per process (the roles share
    the machine's cores, and a fixed thread count keeps the confidences bit-identical from run to
    run) and MALLOC_TUNING; ``extra`` (the caller's) wins over both."""
    return {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", **MALLOC_TUNING, **extra}
