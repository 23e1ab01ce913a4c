"""The options every command of the stack (``d3arc``, ``flight-sim``, ``rc-station``, ``uav-agent``)
spells the same way, written once: the verbosity (``-v/--verbose``, ``-q/--quiet``), the Zenoh router
port (``--zenoh-port``), where a mission's files go by default (``out/<mission>-<seed>/``), and hidden
deprecated spellings that still work. The scenario options (``--scenario FILE``, ``--set``) are
:func:`d3arc.config.add_scenario_options`.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

# Every file of one mission (its log, summary, tlogs, role logs) goes here unless a command is told
# otherwise, whichever command writes it: ``d3arc run``, or the roles started by hand.
OUT_ROOT = Path("out")


def mission_out_dir(config) -> Path:
    """``out/<mission name>-<seed>``: the default output folder of every command that writes a mission."""
    return OUT_ROOT / f"{config.mission.name}-{config.mission.seed}"


def add_verbosity_options(parser: argparse.ArgumentParser, *, quiet_help: str = "log warnings only",
                          verbose_help: str = "debug logging") -> None:
    """``-v/--verbose`` and ``-q/--quiet`` (one or the other), parsed into ``args.verbose`` and
    ``args.quiet``; :func:`log_level` turns them into a logging level."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", action="store_true", help=verbose_help)
    group.add_argument("-q", "--quiet", action="store_true", help=quiet_help)


def log_level(args: argparse.Namespace) -> int:
    """DEBUG with ``-v``, WARNING with ``-q``, else INFO."""
    if getattr(args, "verbose", False):
        return logging.DEBUG
    return logging.WARNING if getattr(args, "quiet", False) else logging.INFO


def add_zenoh_port_option(parser: argparse.ArgumentParser, *, default: str = "7447",
                          old: tuple[str, ...] = ()) -> None:
    """``--zenoh-port P`` into ``args.zenoh_port`` (None when not given: the caller's default, which
    ``default`` names in the help). ``old``: former spellings, still accepted, hidden and deprecated."""
    parser.add_argument("--zenoh-port", type=int, default=None, metavar="P",
                        help=f"Zenoh router port on loopback (default: {default})")
    for flag in old:
        add_deprecated(parser, flag, "--zenoh-port", dest="zenoh_port", type=int)


class _Deprecated(argparse.Action):
    """Stores like ``store``, after telling the user the spelling that replaced this one."""

    def __init__(self, option_strings, dest, *, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        if values is None:   # an optional positional that was not given
            return
        old = option_string or f"{self.metavar} as a positional argument"
        print(f"{parser.prog}: {old} is deprecated: use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_deprecated(parser: argparse.ArgumentParser, old: str, new: str, *, dest: str, **kwargs) -> None:
    """An old spelling of an option (``--port``), kept working but left out of ``--help``: it stores
    into ``dest`` as ``new`` does and says on stderr that ``new`` replaced it. ``old`` without a
    leading ``-`` is an old optional positional argument (``SCENARIO``) of the same kind."""
    if old.startswith("-"):
        parser.add_argument(old, dest=dest, action=_Deprecated, new=new, default=None, help=argparse.SUPPRESS,
                            **kwargs)
    else:
        parser.add_argument(dest, metavar=old, nargs="?", action=_Deprecated, new=new, default=None,
                            help=argparse.SUPPRESS, **kwargs)
