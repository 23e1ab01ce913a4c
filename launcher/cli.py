"""``d3arc``: the orchestration command. Subcommands live in ``launcher.commands``."""

from __future__ import annotations

import argparse
import logging
import sys

from .commands import register_all
from d3arc.cli_options import log_level
from d3arc.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="d3arc", description="D3ARC cooperative wildfire detection: configure, run and evaluate missions.")
    register_all(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if hasattr(args, "verbose"):   # the commands with -v/-q (d3arc.cli_options.add_verbosity_options)
        logging.basicConfig(level=log_level(args), format="d3arc: %(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"d3arc: bad scenario: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
