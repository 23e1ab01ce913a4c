"""``flight-sim``: the simulator (``flight_sim/app.py``), or, given a TOOL, one of the world's tools
(``flight-sim render``, ``flight-sim map``: ``flight_sim/tools``)."""

from __future__ import annotations

import argparse
import sys

from d3arc.cli_options import add_verbosity_options, add_zenoh_port_option
from d3arc.config import add_scenario_options

from .tools.cli import register as register_tools


USAGE = """flight-sim [OPTIONS]          the simulator
       flight-sim TOOL [OPTIONS]     a tool: render or map (flight-sim TOOL --help)"""

EPILOG = """examples:
  flight-sim --vehicles 3 --speed 1 --scenario my.toml
  flight-sim render --site 3 --looking-at --distance 250 --altitude 40 -o far.png
  flight-sim map -o map.png

Vehicle i (sysid i+1) listens on 127.0.0.1:<listen-port + i> and sends to 127.0.0.1:<base-port + i>
(MAVSDK: udpin://0.0.0.0:14540+i); every vehicle also sends to the GCS port (QGroundControl's 14550)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flight-sim", usage=USAGE, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="N vehicles in one world, PX4 SITL's ports, one clock; or, with a "
                                            "TOOL, a look at the world without flying.")
    p.add_argument("--vehicles", "-n", type=int, default=1, metavar="N", help="number of vehicles (1..16)")
    add_scenario_options(p)
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4", help="autopilot the vehicles imitate")
    p.add_argument("--speed", type=float, default=1.0, metavar="K", help="simulated seconds per wall second (default 1)")
    p.add_argument("--fast", action="store_true", help="run as fast as the CPU allows (benchmarks)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after this many simulated seconds")
    p.add_argument("--base-port", type=int, metavar="P", default=14540, help="vehicle i sends to this + i")
    p.add_argument("--listen-port", type=int, metavar="P", default=14580, help="vehicle i listens on this + i")
    p.add_argument("--gcs-port", type=int, metavar="P", default=14550, help="GCS port every vehicle sends to (0: none)")
    p.add_argument("--gcs-bind-port", type=int, metavar="P", default=18570, help="vehicle i's GCS link binds this + i")
    p.add_argument("--world", choices=("forest", "empty"), default="forest",
                   help="forest: the scenario's mountain forest (default); empty: flat ground, no trees, no "
                        "fire (PX4 SITL's empty world); not with --lockstep")
    p.add_argument("--spawn", default=None, metavar="X,Y[;X,Y...]",
                   help="spawn points in world ENU metres (default: near the base station)")
    p.add_argument("--tlog-dir", default=None, metavar="DIR",
                   help="where vehicle<sysid>.tlog files go: with --lockstep the mission's folder (default: "
                        "out/<mission name>-<seed>), else flight_sim_logs/ in the working directory")
    p.add_argument("--no-tlog", action="store_true", help="write no telemetry logs")
    p.add_argument("--lockstep", action="store_true",
                   help="host the mission: Zenoh router, radio shaping, the lockstep time master, camera frames")
    add_zenoh_port_option(p, default="7447, with --lockstep; D3ARC_ZENOH_LISTEN overrides")
    p.add_argument("--no-degradation", action="store_true",
                   help="--lockstep: leave limited-detection robots' cameras undegraded (their cap still applies)")
    add_verbosity_options(p)
    register_tools(p.add_subparsers(dest="tool", metavar="TOOL", prog="flight-sim",
                                    title="tools (flight-sim TOOL --help)"))
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.tool is not None:
        from .tools.cli import run as run_tool
        return run_tool(args)
    from .app import run
    return run(args)


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    exit_process(main())
