"""``d3arc config show``: the resolved scenario configuration."""

from __future__ import annotations

import argparse
import sys

from ..config import dumps, load


def add_scenario_args(parser: argparse.ArgumentParser) -> None:
    """The scenario file and ``--set`` overrides, shared by every command that takes a scenario."""
    parser.add_argument("scenario", nargs="?", help="scenario TOML file (default: the built-in defaults)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one field, e.g. --set mission.robots=3 (repeatable)")


def _show(args: argparse.Namespace) -> int:
    config = load(args.scenario, args.overrides)
    sys.stdout.write(dumps(config, comments=not args.bare))
    return 0


def register(sub) -> None:
    config = sub.add_parser("config", help="inspect the scenario configuration")
    config_sub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show = config_sub.add_parser("show", help="print the resolved configuration as TOML that loads back unchanged")
    add_scenario_args(show)
    show.add_argument("--bare", action="store_true", help="omit the description comments")
    show.set_defaults(func=_show)
