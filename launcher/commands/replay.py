"""``d3arc replay MISSION_DIR [-o mission.gif]``: one mission drawn on the top-down map from its records.

    d3arc replay out/eval/baselines/missions/strategy-d3arc_s0001 -o d3arc-s1.gif
    d3arc replay out/default-1 -o default.mp4 --frames 300 --fps 20        # .mp4 needs ffmpeg

Reads the folder's mission.jsonl, scenario.toml and summary.json; nothing is simulated again. Draws
each robot's track and heading, the camera footprint, the fire and its smoke, the coverage regions
as the RC classified them, calls for aid and the robots that answer them, offloads, eta_k and the
mission clock (``launcher.evaluation.replay`` says how each is read from the records). Exit status:
0 written, 2 not a mission folder or an output it cannot write.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..evaluation.replay import ReplayError, render


def _replay(args: argparse.Namespace) -> int:
    out = Path(args.output) if args.output else Path(args.mission) / "replay.gif"
    try:
        count = render(Path(args.mission), out, frames=args.frames, size_px=args.size, fps=args.fps,
                       whole_world=args.whole_world)
    except ReplayError as exc:
        print(f"d3arc replay: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}: {count} frames, {out.stat().st_size / 1024:.0f} KiB")
    return 0


def register(sub) -> None:
    p = sub.add_parser("replay", help="draw one mission from its records as a GIF (or MP4)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("mission", metavar="MISSION_DIR", help="a mission's folder (mission.jsonl, scenario.toml)")
    p.add_argument("-o", "--output", metavar="FILE", help="a .gif, or .mp4 with ffmpeg (default MISSION_DIR/replay.gif)")
    p.add_argument("--frames", type=int, default=120, metavar="N", help="frames from t_1 to the end (default 120)")
    p.add_argument("--size", type=int, default=480, metavar="PX", help="the map's side in pixels (default 480)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    p.add_argument("--whole-world", action="store_true",
                   help="draw the whole world (default: the part the robots, the base station and the fire are in)")
    p.set_defaults(func=_replay)
