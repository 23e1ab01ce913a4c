"""``d3arc campaign``: many missions as a campaign on Dask distributed, resumable from its folder.

    d3arc campaign --missions 4 --set mission.robots=2 --set mission.time_limit_s=60 --workers 2
    d3arc campaign --scenario my.toml --missions 300 --vary mission.strategy=d3arc,d3ar,ch-rbs --out runs/r3
    d3arc campaign --missions 300 --vary mission.strategy=d3arc,d3ar,ch-rbs --plan
    d3arc campaign ... --address tcp://10.0.0.1:8786       # a running Dask scheduler and its workers

The missions are the cross product of the ``--vary`` values with ``--missions`` seeds each (from
``--first-seed``); every setup meets the same seeds. Run the same command again to go on: recorded
missions are kept, the rest run. Exit status: 0 every mission recorded (failed ones included: see
``--retry-failed``), 1 the engine failed, 2 a bad request, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from d3arc.cli_options import OUT_ROOT, add_verbosity_options
from d3arc.config import ConfigError, add_scenario_options, load

from ..campaign.plan import CampaignRequest, Variation, plan
from ..campaign.runner import Options, run
from ..campaign.store import CampaignError


def _request(args: argparse.Namespace) -> CampaignRequest:
    return CampaignRequest(scenario=args.scenario, overrides=tuple(args.overrides), missions=args.missions,
                           variations=tuple(Variation.parse(v) for v in args.vary), first_seed=args.first_seed,
                           flavour=args.flavour)


def _campaign(args: argparse.Namespace) -> int:
    try:
        request = _request(args)
        missions = plan(request)
    except ConfigError as exc:
        print(f"d3arc campaign: bad request: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else OUT_ROOT / f"campaign-{request.token()}"
    if args.plan:
        for m in missions:
            print(f"{m.id}\tseed {m.seed}\t{m.setup_text()}")
        print(f"{len(missions)} missions -> {out}/", file=sys.stderr)
        return 0
    config = load(args.scenario, args.overrides)
    options = Options(workers=args.workers, address=args.address,
                      cpus_per_mission=config.campaign.cpus_per_mission,
                      wall_limit_s=args.wall_limit or config.campaign.mission_wall_limit_s,
                      retry_failed=args.retry_failed, keep_tlogs=args.tlogs, progress=not args.quiet,
                      verbose=args.verbose, persistent=args.persistent)
    try:
        return run(request, out, options)
    except CampaignError as exc:
        print(f"d3arc campaign: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"d3arc campaign: the engine failed: {exc}", file=sys.stderr)
        return 1


def register(sub) -> None:
    p = sub.add_parser("campaign", help="many missions on Dask distributed, resumable",
                       description=__doc__.split("\n\n")[0])
    add_scenario_options(p, old=("SCENARIO",))
    p.add_argument("--missions", type=int, required=True, metavar="M", help="seeds per setup")
    p.add_argument("--vary", action="append", default=[], metavar="SECTION.KEY=V1,V2,...",
                   help="run every value of this key (repeatable: the cross product of all)")
    p.add_argument("--first-seed", type=int, default=0, metavar="S", help="seeds S .. S+M-1 (default 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="local worker processes, each one mission at a time (default 1; ignored with --address)")
    p.add_argument("--address", metavar="tcp://HOST:PORT", help="join this running Dask scheduler")
    p.add_argument("--out", metavar="DIR", help="campaign folder (default: out/campaign-<request hash>)")
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4", help="autopilot flavour")
    p.add_argument("--plan", action="store_true", help="print the missions and stop")
    p.add_argument("--retry-failed", action="store_true", help="run the missions recorded as failed again")
    p.add_argument("--tlogs", action="store_true", help="keep the vehicles' tlogs in each mission's folder")
    p.add_argument("--wall-limit", type=float, default=None, metavar="S",
                   help="give a mission up after S wall seconds (default: campaign.mission_wall_limit_s)")
    p.add_argument("--no-persistent-stacks", dest="persistent", action="store_false",
                   help="start every mission as a d3arc run of its own instead of on the worker's persistent "
                        "stack (launcher/stack.py: roles forked from one launcher that imported everything once)")
    add_verbosity_options(p, quiet_help="no progress bar: only failures and the final table",
                          verbose_help="the missions' roles log at debug level")
    p.set_defaults(func=_campaign)
