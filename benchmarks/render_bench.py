"""Camera rendering speed: a 33-frame sensing window at the CNN input resolution, and one 1920x1080 frame.

Targets, on one core: the window in <= 150 ms, the full-HD frame in <= 250 ms, each from a
fresh pose (the static background rendered once, then every frame's fire, smoke and camera effects).

    .venv/bin/python benchmarks/render_bench.py [--repeats N]

Runs single-threaded (OpenCV and BLAS pinned to one thread) so the figure is per core. On a shared
machine read the CPU-time figures: wall time there includes waiting for the core.
"""

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402

from d3arc.config import load  # noqa: E402
from flight_sim.camera import Camera  # noqa: E402
from flight_sim.world import CameraPose, World  # noqa: E402
from flight_sim.camera.scene import scene_of  # noqa: E402


def poses(world, n):
    """Poses around the fire at 40..250 m, looking at it, 25..60 m above the ground."""
    f = world.fire
    out = []
    for i in range(n):
        az = 360.0 * i / n + 17
        dist = 40 + 210 * ((i * 0.618) % 1.0)
        x = min(max(f.x - dist * math.sin(math.radians(az)), 5), 525)
        y = min(max(f.y - dist * math.cos(math.radians(az)), 5), 525)
        z = world.terrain_height(x, y) + 25 + 35 * ((i * 0.37) % 1.0)
        dx, dy, dz = f.x - x, f.y - y, f.z + 12 - z
        yaw = math.degrees(math.atan2(dx, dy)) % 360
        tilt = min(90.0, max(0.0, math.degrees(math.atan2(-dz, math.hypot(dx, dy)))))
        out.append(CameraPose(x, y, min(z, 160), yaw, tilt))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=6, help="poses per measurement")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    config = load(overrides=["mission.fire_site=5", "mission.base_station_site=0"])
    world = World.from_config(config)
    t0 = time.perf_counter()
    scene_of(world)
    print(f"scene build (once per world): {1e3 * (time.perf_counter() - t0):.0f} ms")
    cnn = Camera.from_config(world, config)
    hd = Camera.from_config(world, config, nominal=True)
    ps = poses(world, args.repeats + 1)
    warm, ps = ps[0], ps[1:]
    cnn.render_window(warm, 0.0)
    hd.render(warm, 0.0)  # warm-up (first-use allocations), on a pose not measured
    # Wall clock and this process's CPU time: on a shared machine the CPU time is the per-core cost.
    runs = {"window": [], "frame": [], "next": []}

    def timed(key, fn):
        w, c = time.perf_counter(), time.process_time()
        fn()
        runs[key].append((time.perf_counter() - w, time.process_time() - c))

    for i, p in enumerate(ps):
        timed("window", lambda: cnn.render_window(p, 3.0 * i))
    for i, p in enumerate(ps):
        timed("frame", lambda: hd.render(p, 3.0 * i))
        timed("next", lambda: hd.render(p, 3.0 * i + 1 / 11))

    def ms(key):
        wall = 1e3 * statistics.median(r[0] for r in runs[key])
        cpu = 1e3 * statistics.median(r[1] for r in runs[key])
        best = 1e3 * min(r[1] for r in runs[key])
        return wall, cpu, best

    w, c, b = ms("window")
    print(f"window of 33 frames at {cnn.width}x{cnn.height}: {w:.0f} ms wall, {c:.0f} ms CPU (best {b:.0f}) "
          f"= {33e3 / c:.0f} FPS; target <= 150 ms")
    w, c, b = ms("frame")
    print(f"one {hd.width}x{hd.height} frame from a new pose: {w:.0f} ms wall, {c:.0f} ms CPU (best {b:.0f}) "
          f"= {1e3 / c:.1f} FPS; target <= 250 ms")
    w, c, b = ms("next")
    print(f"next {hd.width}x{hd.height} frame of the same pose (cached background): {w:.0f} ms wall, "
          f"{c:.0f} ms CPU (best {b:.0f}) = {1e3 / c:.1f} FPS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
