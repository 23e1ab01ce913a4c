"""``d3arc eval``: the paper's three evaluation rounds as campaigns, and their report.

    d3arc eval single-robot                     # round 1: 1 robot, 3 / 5 / 10 min, 100 missions each
    d3arc eval cooperation --workers 2          # round 2: 1-4 robots x D3ARC / D3AR, 3 min
    d3arc eval baselines --missions 300 --address tcp://10.0.0.1:8786 --out /shared/round3
    d3arc eval report out/eval/single-robot out/eval/cooperation out/eval/baselines --out out/eval/report

A round is a ``d3arc campaign`` (resumable: run the same command again to go on; parallel on
``--workers`` or a Dask scheduler at ``--address``; failed missions recorded) into ``out/eval/<round>/``,
whose report (Markdown, CSV, plots) goes to ``out/eval/<round>/report/`` when it ends. A mission is
given up after ``campaign.mission_wall_limit_s`` wall seconds (``--set`` it). Exit status:
0 every mission recorded, 1 the engine failed, 2 a bad request, missing networks or another
campaign's folder, 130 interrupted. Metrics and their definitions: docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from d3arc.cli_options import OUT_ROOT, add_verbosity_options
from d3arc.config import ConfigError, add_scenario_options, load
from d3arc.decision.rfnn import NETWORKS_DIR

from ..campaign.plan import plan
from ..campaign.runner import Options
from ..campaign.store import CampaignError
from ..evaluation.report import write_reports
from ..evaluation.rounds import FIRST_SEED, ROUNDS, request, run_round

EVAL_ROOT = OUT_ROOT / "eval"


def _round(args: argparse.Namespace) -> int:
    rnd = ROUNDS[args.round]
    try:
        req = request(rnd, missions=args.missions, scenario=args.scenario, overrides=args.overrides,
                      first_seed=args.first_seed)
        missions = plan(req)
    except ConfigError as exc:
        print(f"d3arc eval: bad request: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else EVAL_ROOT / rnd.name
    if args.plan:
        for m in missions:
            print(f"{m.id}\tseed {m.seed}\t{m.setup_text()}")
        print(f"{rnd.title}: {len(missions)} missions -> {out}/", file=sys.stderr)
        return 0
    # The campaign section (cpus per mission, a mission's wall limit) comes from the scenario and --set.
    campaign = load(args.scenario, req.overrides).campaign
    options = Options(workers=args.workers, address=args.address, cpus_per_mission=campaign.cpus_per_mission,
                      wall_limit_s=campaign.mission_wall_limit_s, retry_failed=args.retry_failed,
                      progress=not args.quiet, verbose=args.verbose)
    try:
        return run_round(rnd, req, out, options, models=Path(args.models))
    except (CampaignError, OSError) as exc:
        engine = isinstance(exc, OSError)
        print(f"d3arc eval: {'the engine failed: ' if engine else ''}{exc}", file=sys.stderr)
        return 1 if engine else 2


def _report(args: argparse.Namespace) -> int:
    try:
        write_reports([Path(d) for d in args.dirs], Path(args.out) if args.out else EVAL_ROOT / "report",
                      plots=not args.no_plots)
    except CampaignError as exc:
        print(f"d3arc eval report: {exc}", file=sys.stderr)
        return 2
    return 0


def register(sub) -> None:
    p = sub.add_parser("eval", help="the paper's evaluation rounds as campaigns, and their report",
                       description=__doc__.split("\n\n")[0])
    rounds = p.add_subparsers(dest="round", required=True, metavar="ROUND")
    for rnd in ROUNDS.values():
        r = rounds.add_parser(rnd.name, help=rnd.title, description=rnd.title)
        add_scenario_options(r)
        r.add_argument("--missions", type=int, default=None, metavar="M",
                       help=f"seeds per setup (default {rnd.missions})")
        r.add_argument("--first-seed", type=int, default=FIRST_SEED, metavar="S",
                       help=f"seeds S .. S+M-1 (default {FIRST_SEED}; the warm-up's start at 1,000,000)")
        r.add_argument("--workers", type=int, default=1, metavar="W",
                       help="local worker processes, each one mission at a time (default 1; ignored with --address)")
        r.add_argument("--address", metavar="tcp://HOST:PORT", help="join this running Dask scheduler")
        r.add_argument("--out", metavar="DIR", help=f"the round's folder (default {EVAL_ROOT / rnd.name})")
        r.add_argument("--models", metavar="DIR", default=str(NETWORKS_DIR),
                       help="the trained networks of the d3arc and d3ar strategies (default: the shipped ones)")
        r.add_argument("--plan", action="store_true", help="print the missions and stop")
        r.add_argument("--retry-failed", action="store_true", help="run the missions recorded as failed again")
        add_verbosity_options(r, quiet_help="no progress bar: only failures and the tables",
                              verbose_help="the missions' roles log at debug level")
        r.set_defaults(func=_round)
    rep = rounds.add_parser("report", help="the metrics table, CSV and plots of campaign folders",
                            description="The fifteen metrics of the paper's table per setup, from each folder's "
                                        "campaign.jsonl alone: <round>.md, <round>.csv, <round>-metrics.png, "
                                        "<round>-time.png.")
    rep.add_argument("dirs", nargs="+", metavar="DIR", help="a round's (or any campaign's) folder")
    rep.add_argument("--out", metavar="DIR", help=f"where the report goes (default {EVAL_ROOT / 'report'})")
    rep.add_argument("--no-plots", action="store_true", help="the tables only")
    rep.set_defaults(func=_report)
