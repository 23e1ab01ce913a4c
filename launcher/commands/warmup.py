"""``d3arc warmup --samples K``: the paper's offline warm-up, as campaigns of ``random`` missions whose
samples go to Parquet shards; it stops at K samples and goes on from there when run again.

    d3arc warmup --samples 30000 --workers 2            # into datasets/rfnn-warmup/
    d3arc warmup --samples 30000 --address tcp://10.0.0.1:8786 --out /shared/warmup
    d3arc warmup --compact                              # only merge finished batches' shards, and exit

Every run first merges each finished batch's per-mission shards into one shard per batch
(``shards/b<NNNN>.parquet``), and again after each batch; ``--compact`` does only that and prints the
shards' files and bytes before and after (exit status 1 when a shard could not be read; it is named
and left in place).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from d3arc.cli_options import add_verbosity_options
from d3arc.config import ConfigError, add_scenario_options, load

from ..campaign.runner import Options
from ..campaign.store import CampaignError
from ..campaign.warmup import Footprint, Warmup, compact_finished

DEFAULT_OUT = Path("datasets") / "rfnn-warmup"


def _compact_only(out: Path) -> int:
    shards = out / "shards"
    if not (out / "campaigns").is_dir():
        print(f"d3arc warmup --compact: {out} holds no warm-up batches ({out / 'campaigns'} is missing)",
              file=sys.stderr)
        return 2
    before = Footprint.of(shards)
    results = compact_finished(out, sys.stderr)
    after = Footprint.of(shards)
    merged = sum(len(r.merged) for r in results)
    print(f"{shards}: {before} -> {after} ({len(results)} finished batches, {merged} missions merged now)")
    return 1 if any(r.bad for r in results) else 0


def _warmup(args: argparse.Namespace) -> int:
    if args.compact:
        try:
            return _compact_only(Path(args.out))
        except CampaignError as exc:
            print(f"d3arc warmup: {exc}", file=sys.stderr)
            return 2
    if args.samples is None:
        print("d3arc warmup: --samples K is required (or --compact)", file=sys.stderr)
        return 2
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
    p.add_argument("--samples", type=int, metavar="K",
                   help="stop once K samples are stored (required unless --compact)")
    p.add_argument("--compact", action="store_true",
                   help="only merge the finished batches' per-mission shards into one shard per batch, and exit")
    p.add_argument("--workers", type=int, default=1, metavar="W", help="local worker processes (default 1)")
    p.add_argument("--address", metavar="tcp://HOST:PORT", help="join this running Dask scheduler")
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help=f"dataset folder (default {DEFAULT_OUT})")
    add_verbosity_options(p, quiet_help="no progress bar", verbose_help="the missions' roles log at debug level")
    p.set_defaults(func=_warmup)
