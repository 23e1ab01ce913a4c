"""``d3arc config show``: the resolved scenario configuration."""

from __future__ import annotations

import argparse
import sys

from d3arc.cli_options import add_verbosity_options
from d3arc.config import add_scenario_options, dumps, load


def _show(args: argparse.Namespace) -> int:
    config = load(args.scenario, args.overrides)
    sys.stdout.write(dumps(config, comments=not args.bare))
    return 0


def register(sub) -> None:
    config = sub.add_parser("config", help="inspect the scenario configuration")
    config_sub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show = config_sub.add_parser("show", help="print the resolved configuration as TOML that loads back unchanged")
    add_scenario_options(show, old=("SCENARIO",))
    show.add_argument("--bare", action="store_true", help="omit the description comments")
    add_verbosity_options(show)
    show.set_defaults(func=_show)
