"""``d3arc detector dataset|train|eval``: make the training set, train both CNNs, measure them."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from d3arc.cli_options import add_verbosity_options
from d3arc.config import add_scenario_options, load

DEFAULT_DATA = Path("out/detector-data")
DEFAULT_WORK = Path("out/detector-train")


def _dataset(args: argparse.Namespace) -> int:
    # Imported here: the generator needs the world and camera, which `train` on D-Fire does not.
    from flight_sim.dataset import DatasetOptions, generate

    config = load(args.scenario, args.overrides)
    opts = DatasetOptions(out=Path(args.out), train_frames=args.train_frames, val_frames=args.val_frames,
                          test_frames=args.test_frames, seed=args.seed, progress=not args.quiet)
    summary = generate(config, opts)
    print(json.dumps(summary))
    return 0


def _train(args: argparse.Namespace) -> int:
    from detectors.model import ModelSpec
    from detectors.train import TrainOptions, train

    config = load(args.scenario, args.overrides)
    spec = ModelSpec(input_height=config.sensing.render_height_px, input_width=config.sensing.render_width_px)
    if len(spec.widths) != config.cv.conv_layers or config.cv.fc_layers != 2:
        print(f"d3arc: the detector has {len(spec.widths)} conv + 2 FC layers; the scenario asks for "
              f"{config.cv.conv_layers} + {config.cv.fc_layers}", file=sys.stderr)
        return 2
    opts = TrainOptions(data=Path(args.data), weights_dir=Path(args.weights), work_dir=Path(args.work),
                        epochs=args.epochs, batch_size=args.batch_size,
                        learning_rate=args.lr if args.lr is not None else config.cv.learning_rate,
                        seed=args.seed, resume=args.resume, threads=args.threads, progress=not args.quiet,
                        spec=spec)
    train(opts, log=lambda line: print(line, file=sys.stderr, flush=True))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from detectors.evaluate import evaluate

    config = load(args.scenario, args.overrides)
    results = evaluate(args.data, args.split, args.weights, roc_png=args.roc, grid_png=args.grid,
                       repeats=args.repeats)
    paper = {"full": config.cv.full_gflops, "quantized": config.cv.quantized_gflops}
    if args.json:
        clean = {k: {f: (None if isinstance(v, float) and math.isnan(v) else v) for f, v in r.items()}
                 for k, r in results.items()}
        print(json.dumps(clean))
        return 0
    print(f"{'':10}{'accuracy':>9}{'precision':>10}{'recall':>8}{'auc':>8}{'ms/frame':>10}{'ms/window':>11}"
          f"{'GFLOPs':>9}{'paper':>8}{'params':>10}{'paper':>8}")
    for kind, r in results.items():
        print(f"{kind:10}{r['accuracy']:9.4f}{r['precision']:10.4f}{r['recall']:8.4f}{r['auc']:8.4f}"
              f"{r['ms_per_frame']:10.2f}{r['ms_per_window']:11.2f}{r['gflops']:9.3f}{paper[kind]:8.2f}"
              f"{r['params'] / 1e6:9.3f}M{config.cv.paper_params / 1e6:7.1f}M")
    q, f = results["quantized"], results["full"]
    print(f"held-out frames: {f['frames']} ({f['positives']} with fire); quantized/full window latency "
          f"{q['ms_per_window'] / f['ms_per_window']:.2f}; windows of 33 frames on one core")
    for name in ("roc", "grid"):
        if getattr(args, name):
            print(f"wrote {getattr(args, name)}")
    return 0


def register(sub) -> None:
    det = sub.add_parser("detector", help="make the detector training set, train and evaluate the CNNs")
    det_sub = det.add_subparsers(dest="detector_command", required=True, metavar="ACTION")

    ds = det_sub.add_parser("dataset", help="render labelled frames from the world in the D-Fire layout")
    add_scenario_options(ds, old=("SCENARIO",))
    ds.add_argument("--out", default=str(DEFAULT_DATA), help="output folder (train/, val/, test/ inside)")
    ds.add_argument("--train-frames", type=int, default=3000)
    ds.add_argument("--val-frames", type=int, default=300)
    ds.add_argument("--test-frames", type=int, default=1000)
    ds.add_argument("--seed", type=int, default=0, help="seed of every draw of the generator")
    add_verbosity_options(ds, quiet_help="no progress bar; log warnings only")
    ds.set_defaults(func=_dataset)

    tr = det_sub.add_parser("train", help="train the Full CNN, quantize it, write full.pt and quantized.pt")
    add_scenario_options(tr, old=("SCENARIO",))
    tr.add_argument("--data", default=str(DEFAULT_DATA),
                    help="a D-Fire-layout folder (train/[val/] with images/ and labels/): ours or the real one")
    tr.add_argument("--weights", default=str(DEFAULT_WORK / "weights"),
                    help="where full.pt and quantized.pt go (the shipped ones: detectors/weights)")
    tr.add_argument("--work", default=str(DEFAULT_WORK), help="checkpoint folder (last.pt after every epoch)")
    tr.add_argument("--epochs", type=int, default=14)
    tr.add_argument("--batch-size", type=int, default=32)
    tr.add_argument("--lr", type=float, default=None, help="peak learning rate (default: cv.learning_rate)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--resume", action="store_true", help="go on from the checkpoint in --work")
    tr.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    add_verbosity_options(tr, quiet_help="no progress bar (the line per epoch stays); log warnings only")
    tr.set_defaults(func=_train)

    ev = det_sub.add_parser("eval", help="measure both CNNs on a held-out split")
    add_scenario_options(ev, old=("SCENARIO",))
    ev.add_argument("--data", default=str(DEFAULT_DATA), help="a D-Fire-layout folder")
    ev.add_argument("--split", default="test", help="split folder inside --data (default: test)")
    ev.add_argument("--weights", default=None, help="folder with full.pt and quantized.pt (default: shipped)")
    ev.add_argument("--json", action="store_true", help='print one JSON line {"full": {...}, "quantized": {...}}')
    ev.add_argument("--roc", default=None, metavar="PNG", help="write the ROC curves here")
    ev.add_argument("--grid", default=None, metavar="PNG", help="write a grid of example frames with scores here")
    ev.add_argument("--repeats", type=int, default=15, help="timed repetitions per latency figure")
    add_verbosity_options(ev)
    ev.set_defaults(func=_eval)
