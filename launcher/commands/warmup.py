"""``d3arc warmup --samples K``: the paper's offline warm-up, as campaigns of ``random`` missions whose
samples go to Parquet shards; it stops at K samples and goes on from there when run again.

    d3arc warmup --samples 30000 --workers 2            # into datasets/rfnn-warmup/
    d3arc warmup --samples 30000 --address tcp://10.0.0.1:8786 --out /shared/warmup
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from d3arc.cli_options import add_verbosity_options
from d3arc.config import ConfigError, add_scenario_options, load

from ..campaign.runner import Options
from ..campaign.store import CampaignError
from ..campaign.warmup import Warmup

DEFAULT_OUT = Path("datasets") / "rfnn-warmup"


def _warmup(args: argparse.Namespace) -> int:
    try:
        config = load(args.scenario, args.overrides)
    except ConfigError as exc:
        print(f"d3arc warmup: bad scenario: {exc}", file=sys.stderr)
        return 2
    if args.samples < 1:
        print("d3arc warmup: --samples must be at least 1", file=sys.stderr)
        return 2
    options = Options(workers=args.workers, address=args.address, cpus_per_mission=config.campaign.cpus_per_mission,
                      wall_limit_s=config.campaign.mission_wall_limit_s, retry_failed=False, progress=False,
                      verbose=args.verbose)
    try:
        return Warmup(Path(args.out), args.samples, scenario=args.scenario, overrides=tuple(args.overrides),
                      options=options, progress=not args.quiet).run()
    except (CampaignError, ConfigError) as exc:
        print(f"d3arc warmup: {exc}", file=sys.stderr)
        return 2


def register(sub) -> None:
    p = sub.add_parser("warmup", help="collect the RFNNs' warm-up samples from random missions",
                       description=__doc__.split("\n\n")[0])
    add_scenario_options(p)
    p.add_argument("--samples", type=int, required=True, metavar="K", help="stop once K samples are stored")
    p.add_argument("--workers", type=int, default=1, metavar="W", help="local worker processes (default 1)")
    p.add_argument("--address", metavar="tcp://HOST:PORT", help="join this running Dask scheduler")
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help=f"dataset folder (default {DEFAULT_OUT})")
    add_verbosity_options(p, quiet_help="no progress bar", verbose_help="the missions' roles log at debug level")
    p.set_defaults(func=_warmup)
