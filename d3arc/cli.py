"""``d3arc``: the orchestration command (configuration; more subcommands register as they are built)."""

from __future__ import annotations

import argparse
import sys

from .config import ConfigError, dumps, load


def _add_scenario_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", help="scenario TOML file (default: the built-in defaults)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override one field, e.g. --set mission.robots=3 (repeatable)")


def _config_show(args: argparse.Namespace) -> int:
    config = load(args.scenario, args.overrides)
    sys.stdout.write(dumps(config, comments=not args.bare))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="d3arc", description="D3ARC cooperative wildfire detection: configure, run and evaluate missions.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    config = sub.add_parser("config", help="inspect the scenario configuration")
    config_sub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show = config_sub.add_parser("show", help="print the resolved configuration as TOML that loads back unchanged")
    _add_scenario_args(show)
    show.add_argument("--bare", action="store_true", help="omit the description comments")
    show.set_defaults(func=_config_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"d3arc: bad scenario: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
