"""``d3arc rfnn train|curve|eval``: the forward-looking networks from the warm-up dataset.

    d3arc rfnn train                          # datasets/rfnn-warmup -> d3arc/decision/networks/
    d3arc rfnn train --lr 5e-6                # the paper's learning rate instead of 3e-4
    d3arc rfnn curve                          # evaluation MAE against 5K, 10K, 20K and all samples
    d3arc rfnn eval --json                    # the shipped networks on the dataset's evaluation split
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from d3arc.cli_options import add_verbosity_options
from d3arc.config import add_scenario_options, load
from d3arc.decision.rfnn import NETWORKS_DIR

from .warmup import DEFAULT_OUT as DEFAULT_DATA

DEFAULT_MODELS = NETWORKS_DIR


def _train(args: argparse.Namespace) -> int:
    from ..rfnn_training import train

    config = load(args.scenario, args.overrides)
    try:
        report = train(config, Path(args.data), Path(args.out), lr=args.lr, epochs=args.epochs,
                       progress=not args.quiet, out=sys.stderr)
    except (ValueError, FileNotFoundError) as exc:
        print(f"d3arc rfnn train: {exc}", file=sys.stderr)
        return 2
    _print(report["networks"], report["samples"], sys.stdout, header=f"{report['samples']} samples from "
           f"{report['missions']} missions, split {report['split']}, lr {report['learning_rate']:g}")
    print(f"wrote {args.out}/ (rfnn-rc.pt, rfnn-robot.pt, reward-normaliser.json, look-forward.json, training.json, "
          f"training-loss.png)")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from ..rfnn_training import evaluate

    config = load(args.scenario, args.overrides)
    try:
        result = evaluate(config, Path(args.models), Path(args.data))
    except (ValueError, FileNotFoundError) as exc:
        print(f"d3arc rfnn eval: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        _print({k: {"evaluation": result[k]} for k in ("rc", "robot")}, result["samples"], sys.stdout)
    return 0


def _curve(args: argparse.Namespace) -> int:
    from ..rfnn_training import learning_curve

    config = load(args.scenario, args.overrides)
    try:
        sizes = [int(v) for v in args.sizes.split(",") if v.strip()]
        result = learning_curve(config, Path(args.data), Path(args.out), sizes, lr=args.lr, epochs=args.epochs,
                                progress=not args.quiet, out=sys.stderr)
    except (ValueError, FileNotFoundError) as exc:
        print(f"d3arc rfnn curve: {exc}", file=sys.stderr)
        return 2
    print(f"{'samples':>8} {'missions':>8} {'rc MAE':>8} {'mean':>8} {'robot MAE':>9} {'mean':>8}")
    for p in result["points"]:
        print(f"{p['samples']:>8} {p['missions']:>8} {p['rc']['mae']:>8.4f} {p['rc']['mae_mean_baseline']:>8.4f} "
              f"{p['robot']['mae']:>9.4f} {p['robot']['mae_mean_baseline']:>8.4f}")
    print(f"wrote {args.out}/learning-curve.png and learning-curve.json")
    return 0


def _print(networks: dict, samples: int, out, header: str = "") -> None:
    if header:
        print(header, file=out)
    print(f"{'network':<8} {'MAE':>9} {'mean MAE':>9} {'ratio':>6} {'RMSE':>9} {'R2':>7} {'eval n':>7}", file=out)
    for kind, n in networks.items():
        e = n["evaluation"]
        ratio = e["mae"] / e["mae_mean_baseline"] if e["mae_mean_baseline"] else float("nan")
        print(f"{kind:<8} {e['mae']:>9.4f} {e['mae_mean_baseline']:>9.4f} {ratio:>6.2f} {e['rmse']:>9.4f} "
              f"{e['r2']:>7.3f} {e['samples']:>7}", file=out)


def register(sub) -> None:
    p = sub.add_parser("rfnn", help="train and evaluate the forward-looking networks (RFNN)",
                       description=__doc__.split("\n\n")[0])
    rsub = p.add_subparsers(dest="rfnn_command", required=True, metavar="ACTION")
    tr = rsub.add_parser("train", help="train both networks on the warm-up dataset")
    add_scenario_options(tr)
    tr.add_argument("--data", default=str(DEFAULT_DATA), metavar="DIR", help=f"warm-up dataset (default {DEFAULT_DATA})")
    tr.add_argument("--out", default=str(DEFAULT_MODELS), metavar="DIR", help="where the networks go (default: the shipped folder, d3arc/decision/networks)")
    tr.add_argument("--lr", type=float, default=None, help="Adam learning rate (default: rfnn.learning_rate, 3e-4; the paper's is 5e-6)")
    tr.add_argument("--epochs", type=int, default=None, help="most epochs (default: rfnn.epochs, 2000)")
    add_verbosity_options(tr, quiet_help="no progress bars")
    tr.set_defaults(func=_train)
    cu = rsub.add_parser("curve", help="evaluation MAE against the number of training samples (a PNG)")
    add_scenario_options(cu)
    cu.add_argument("--data", default=str(DEFAULT_DATA), metavar="DIR", help=f"warm-up dataset (default {DEFAULT_DATA})")
    cu.add_argument("--out", default="docs/figures", metavar="DIR", help="where the plot goes (default docs/figures)")
    cu.add_argument("--sizes", default="5000,10000,20000", metavar="N,N,...",
                    help="training-sample counts besides all of them (default 5000,10000,20000)")
    cu.add_argument("--lr", type=float, default=None, help="Adam learning rate (default: rfnn.learning_rate)")
    cu.add_argument("--epochs", type=int, default=None, help="most epochs (default: rfnn.epochs)")
    add_verbosity_options(cu, quiet_help="no progress bars")
    cu.set_defaults(func=_curve)
    ev = rsub.add_parser("eval", help="the networks' MAE, RMSE and R2 on the evaluation split")
    add_scenario_options(ev)
    ev.add_argument("--models", default=str(DEFAULT_MODELS), metavar="DIR", help="the networks (default: the shipped ones)")
    ev.add_argument("--data", default=str(DEFAULT_DATA), metavar="DIR", help=f"warm-up dataset (default {DEFAULT_DATA})")
    ev.add_argument("--json", action="store_true", help='one JSON line: {"rc": {...}, "robot": {...}, "samples": N}')
    ev.set_defaults(func=_eval)
