"""The flight-sim process: N vehicles in one world, PX4 SITL's ports, one clock. Its options are
``flight_sim/cli.py``'s (the ``flight-sim`` command without a tool)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from pathlib import Path

from d3arc.cli_options import log_level, mission_out_dir
from d3arc.geo import WORLD_ORIGIN, world_origin

from .sim import Ports, Simulation
from .world.world import CLEARING_RADIUS_M

STANDALONE_TLOG_DIR = "flight_sim_logs"   # under the working directory, as PX4 SITL keeps its logs beside it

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


def empty_world(config):
    """PX4 SITL's empty world: level ground at the world floor, no trees, no fire, the base station (and
    so the spawn points) in the middle of the scenario's box."""
    from .world import World

    w = config.world
    return World.flat((w.size_x_m, w.size_y_m, w.size_z_m), base_station=(w.size_x_m / 2, w.size_y_m / 2))


def describe_world(sim: Simulation, kind: str) -> list[str]:
    """The start-up lines that say what the vehicles fly in and where they are on the globe."""
    world = sim.world
    lines = []
    if kind == "empty":
        lines.append("world: empty (level ground, no trees, no fire)")
    else:
        f = world.forest
        lines.append(f"world: mountain forest, {len(f)} conifers {f.height.min():.1f}-{f.height.max():.1f} m tall; "
                     f"a {CLEARING_RADIUS_M:.0f} m tree-free clearing round each base station at "
                     + ", ".join(f"({b[0]:.0f}, {b[1]:.0f})" for b in world.base_station_sites)
                     + " (world ENU m); the mission's base station is the one at "
                     + f"({world.base_station[0]:.0f}, {world.base_station[1]:.0f}), "
                     + "where vehicles spawn without --spawn")
    if sim.standalone:
        lat, lon, alt = sim.geo.to_geodetic(*sim.vehicles[0].origin)
        where = ("PX4's default home" if world_origin(sim.config.world) == WORLD_ORIGIN
                 else "the scenario's world origin")
        lines.append(f"vehicle 0 at {where} {lat:.6f}, {lon:.6f}, {alt:.0f} m AMSL; no geofence but one "
                     "a client uploads (or GF_MAX_*); beyond the modelled land the ground goes on level, treeless")
    return lines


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
    world_kind = getattr(args, "world", "forest")
    if args.lockstep and world_kind != "forest":
        print("flight-sim: --world empty is for flying alone; a mission (--lockstep) flies its scenario's world",
              file=sys.stderr)
        return 2
    ports = Ports(args.base_port, args.listen_port, args.gcs_port, args.gcs_bind_port)
    tlog_dir = None
    if not args.no_tlog:
        default = mission_out_dir(config) if args.lockstep else Path(STANDALONE_TLOG_DIR)
        tlog_dir = str(Path(args.tlog_dir or default).resolve())
    try:
        world = empty_world(config) if world_kind == "empty" else None
        sim = Simulation(config, args.vehicles, args.flavour, world=world, ports=ports, spawn=spawn,
                         tlog_dir=tlog_dir, standalone=not args.lockstep)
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
    log.info("GCS port %s, speed %s", ports.gcs or "off", "max" if args.fast else f"{args.speed:g}x")
    log.info("telemetry logs: %s", f"{tlog_dir}/vehicle<sysid>.tlog" if tlog_dir else "off (--no-tlog)")
    for line in describe_world(sim, world_kind):
        log.info("%s", line)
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
