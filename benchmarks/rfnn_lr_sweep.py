"""Both RFNNs trained at several Adam learning rates on the warm-up dataset, in one run: the figures
that chose ``rfnn.learning_rate`` (docs/learning.md), with the validation curves as a PNG.

    .venv/bin/python benchmarks/rfnn_lr_sweep.py                                  # 1e-3 .. 5e-6
    .venv/bin/python benchmarks/rfnn_lr_sweep.py --rates 1e-3,5e-6 --png /tmp/lr.png

Each rate trains exactly as ``d3arc rfnn train`` does (the same split by mission, the same early
stopping, at most ``rfnn.epochs`` epochs). A rate has converged when early stopping ended it before the
epoch budget. The choice is by the best validation MSE; the evaluation split's MAE against predicting
the mean is printed beside it but is not what chooses. Prints the machine beside the wall times.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.machine import describe  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(ROOT / "datasets" / "rfnn-warmup"))
    ap.add_argument("--rates", default="1e-3,3e-4,1e-4,3e-5,5e-6")
    ap.add_argument("--png", default=str(ROOT / "docs" / "figures" / "rfnn-learning-rates.png"))
    ap.add_argument("--json", action="store_true", help="one JSON line with every rate's figures")
    args = ap.parse_args(argv)

    from d3arc.config import load as load_config
    from d3arc.decision import rfnn
    from launcher.rfnn_training import features, figures, prepare, train_one

    config = load_config(None, ())
    data, _, y_all, parts = prepare(config, Path(args.data), sys.stderr)
    print(describe())
    print(f"{len(y_all)} samples, split {({k: len(v) for k, v in parts.items()})}, at most {config.rfnn.epochs} epochs")
    print(f"{'rate':>7} {'network':<7} {'epochs':>6} {'converged':>9} {'best val MSE':>12} {'eval MAE/mean':>13} "
          f"{'R2':>6} {'wall s':>7}")
    results, curves = [], {}
    for rate in (float(v) for v in args.rates.split(",")):
        for kind in ("rc", "robot"):
            x_all = features(data, kind)
            x = {k: x_all[v] for k, v in parts.items()}
            y = {k: y_all[v] for k, v in parts.items()}
            t = train_one(config, kind, x, y, lr=rate, epochs=config.rfnn.epochs, progress=False)
            ev = figures(y["evaluation"], rfnn.Estimator(t.model)(x["evaluation"]), float(y["train"].mean()))
            row = {"rate": rate, "network": kind, "epochs": t.epochs, "converged": t.epochs < config.rfnn.epochs,
                   "best_validation_mse": min(t.curve["validation"]), "eval_mae_over_mean": ev["mae"] / ev["mae_mean_baseline"],
                   "r2": ev["r2"], "wall_s": t.wall_s}
            results.append(row)
            curves[(rate, kind)] = t.curve["validation"]
            print(f"{rate:>7g} {kind:<7} {t.epochs:>6} {str(row['converged']):>9} {row['best_validation_mse']:>12.3f} "
                  f"{row['eval_mae_over_mean']:>13.3f} {ev['r2']:>6.3f} {t.wall_s:>7.1f}", flush=True)
    for kind in ("rc", "robot"):
        best = min((r for r in results if r["network"] == kind), key=lambda r: r["best_validation_mse"])
        print(f"best by validation MSE, {kind} network: {best['rate']:g}")
    _plot(curves, Path(args.png), f"{len(y_all)} samples")
    print(f"wrote {args.png}")
    if args.json:
        print(json.dumps({"samples": int(len(y_all)), "results": results}))
    return 0


def _plot(curves: dict, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, kind in zip(axes, ("rc", "robot")):
        for (rate, k), values in curves.items():
            if k == kind:
                ax.plot(range(1, len(values) + 1), values, label=f"lr {rate:g}")
        ax.set_xscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation MSE of rr")
        ax.set_title(f"{kind} RFNN")
        ax.legend()
    fig.suptitle(f"learning rates, {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
