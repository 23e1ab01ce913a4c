"""The flight-sim process: N vehicles in one world, PX4 SITL's ports, one clock. Its options are
``flight_sim/cli.py``'s (the ``flight-sim`` command without a tool)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time

from d3arc.cli_options import log_level, mission_out_dir

from .sim import Ports, Simulation

log = logging.getLogger("flight_sim")


def _spawn(text: str | None):
    if not text:
        return None
    pts = []
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        x, y = (float(c) for c in part.split(",")[:2])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"spawn point {part!r} is not finite")
        pts.append((x, y))
    return pts


def run(args: argparse.Namespace) -> int:
    """The simulator, with ``flight-sim``'s options parsed; the exit status."""
    logging.basicConfig(level=log_level(args),
                        format="%(asctime)s flight-sim %(levelname)s %(message)s", stream=sys.stderr)
    from d3arc.config import ConfigError, load
    try:
        config = load(args.scenario, args.overrides)
    except (ConfigError, OSError) as e:
        print(f"flight-sim: {e}", file=sys.stderr)
        return 2
    if not 1 <= args.vehicles <= 16:
        print("flight-sim: --vehicles must be 1..16", file=sys.stderr)
        return 2
    if not (args.speed > 0 or args.fast) or (math.isinf(args.speed) and not args.fast):
        print("flight-sim: --speed must be a positive number (use --fast for as fast as possible)", file=sys.stderr)
        return 2
    try:
        spawn = _spawn(args.spawn)
    except ValueError as e:
        print(f"flight-sim: --spawn: {e}", file=sys.stderr)
        return 2
    ports = Ports(args.base_port, args.listen_port, args.gcs_port, args.gcs_bind_port)
    tlog_dir = None if args.no_tlog else (args.tlog_dir or str(mission_out_dir(config)))
    try:
        sim = Simulation(config, args.vehicles, args.flavour, ports=ports, spawn=spawn, tlog_dir=tlog_dir)
    except OSError as e:
        print(f"flight-sim: cannot open the MAVLink ports: {e}", file=sys.stderr)
        return 1
    except ValueError as e:
        print(f"flight-sim: {e}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def _stop(signum, frame):
        stop["now"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    for v in sim.vehicles:
        x, y, z = v.position()
        log.info("vehicle %d (sysid %d, %s): udp listen 127.0.0.1:%d -> 127.0.0.1:%d, spawn ENU (%.1f, %.1f, %.1f)",
                 v.index, v.sysid, args.flavour, ports.listen + v.index, ports.base + v.index, x, y, z)
    log.info("GCS port %s, speed %s, tlogs %s", ports.gcs or "off", "max" if args.fast else f"{args.speed:g}x",
             tlog_dir or "off")
    try:
        if args.lockstep:
            return _run_lockstep(sim, config, stop, args)
        wall0 = time.monotonic()
        sim.run(speed=0.0 if args.fast else args.speed, duration=args.duration, should_stop=lambda: stop["now"])
        wall = time.monotonic() - wall0
        log.info("simulated %.1f s in %.1f s wall (%.1fx)", sim.t, wall, sim.t / max(wall, 1e-9))
    finally:
        sim.close()
    return 0


def _run_lockstep(sim: Simulation, config, stop, args) -> int:
    from comms.session import DEFAULT_PORT

    from .mission_host import MissionHost

    if config.mission.robots != len(sim.vehicles):
        print(f"flight-sim: --lockstep: the scenario has {config.mission.robots} robots (mission.robots) but "
              f"--vehicles is {len(sim.vehicles)}; the time master would wait for robots that never come",
              file=sys.stderr)
        return 2
    port = args.zenoh_port or DEFAULT_PORT
    try:
        host = MissionHost(sim, config, port, degrade_limited=not args.no_degradation)
    except Exception as e:  # zenoh raises its own error type when the port is taken
        print(f"flight-sim: cannot host the mission on Zenoh port {port}: {e}", file=sys.stderr)
        return 1
    log.info("mission %r: Zenoh router on port %d, lockstep participants rc + %d robots",
             config.mission.name, port, len(sim.vehicles))
    try:
        host.run(should_stop=lambda: stop["now"] or (args.duration is not None and sim.t >= args.duration))
    finally:
        host.close()
    return 1 if host.failed else 0
