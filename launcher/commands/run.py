"""``d3arc run [--scenario FILE] [--set key=value ...] [--out DIR]``: one mission, every role a process.

    d3arc run                                  # the default scenario, into out/<mission>-<seed>/
    d3arc run --scenario my.toml --set mission.robots=3 --out runs/three

The configuration is resolved once and written to ``DIR/scenario.toml``; every role reads that file.
Roles (separate OS processes, each in its own process group, logs in ``DIR/logs/``):

    flight-sim --lockstep   the vehicles, the world, the Zenoh router, the radio, the mission clock,
                            the cameras; tlogs into DIR                                      (essential)
    rc-station              decisions, remote detection, mission.jsonl and summary.json      (essential)
    uav-agent --id I        one per robot; one that dies is reported and the mission goes on

Ports are free loopback ports picked per run (``launcher.ports``), so that runs and tests side by side
do not meet; the mission itself is ``launcher.mission.MissionRun``. Exit status: 0 finished mission,
1 a role died or the RC wrote no summary, 2 bad scenario, 130 interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from d3arc.cli_options import add_verbosity_options, add_zenoh_port_option, mission_out_dir
from d3arc.config import add_scenario_options, load
from d3arc.decision.rfnn import NETWORKS_DIR
from launcher.mission import MissionRun


def _run(args: argparse.Namespace) -> int:
    config = load(args.scenario, args.overrides)
    out = Path(args.out) if args.out else mission_out_dir(config)
    return MissionRun(config, out, models=args.models, flavour=args.flavour, wall_limit_s=args.wall_limit,
                      spawn=args.spawn, prefork=args.prefork, zenoh_port=args.zenoh_port, verbose=args.verbose,
                      progress=not args.quiet).run()


def register(sub) -> None:
    p = sub.add_parser("run", help="run one mission: flight-sim, rc-station and N uav-agents as processes",
                       description=__doc__.split("\n\n")[0])
    add_scenario_options(p, old=("SCENARIO",))
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/<mission name>-<seed>)")
    p.add_argument("--models", metavar="DIR", default=str(NETWORKS_DIR),
                   help="trained networks for the d3arc/d3ar strategies (default: the shipped ones, "
                        "d3arc/decision/networks)")
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4",
                   help="the autopilot the simulated vehicles imitate and the agents speak to (default px4)")
    p.add_argument("--spawn", metavar="X,Y[;X,Y...]",
                   help="where the vehicles stand at the start, world ENU metres (default: near the base station)")
    p.add_argument("--wall-limit", type=float, default=None, metavar="S",
                   help="give up after S wall seconds (the RC is asked to stop and write its summary; exit 1)")
    p.add_argument("--no-prefork", dest="prefork", action="store_false",
                   help="start the RC and the agents as fresh interpreters, each importing torch itself, instead "
                        "of forking them from one launcher that imported it once (launcher.prefork)")
    add_zenoh_port_option(p, default="a free port, picked per run")
    add_verbosity_options(p, verbose_help="the roles log at debug level (DIR/logs/)",
                          quiet_help="no progress lines: only problems and the summary")
    p.set_defaults(func=_run)
