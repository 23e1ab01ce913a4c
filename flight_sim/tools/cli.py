"""``flight-sim render`` and ``flight-sim map``: look at the world without flying.

    flight-sim render --site 3 --at 250 180 90 --yaw 40 --tilt 20 -o view.png
    flight-sim render --site 3 --looking-at --distance 250 --altitude 40 -o far.png
    flight-sim map -o map.png

The tools are subcommands of ``flight-sim`` (``flight_sim/cli.py`` adds them with :func:`register`).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

from d3arc.config import add_scenario_options

if TYPE_CHECKING:
    import numpy as np


def register(sub) -> None:
    """Add ``render`` and ``map`` to ``flight-sim``'s subcommands (``args.tool`` names the one given)."""

    def common(sp):
        add_scenario_options(sp, old=("--config",))
        sp.add_argument("--base-station", type=int, default=None, metavar="B",
                        help="base-station site (default: the scenario's mission.base_station_site)")
        sp.add_argument("-o", "--output", required=True, help="PNG file to write")

    r = sub.add_parser("render", help="render one camera view", description="Render one camera view.")
    common(r)
    r.add_argument("--site", type=int, default=None, metavar="S",
                   help="fire site 0..N-1 (default: the scenario's mission.fire_site)")
    r.add_argument("--no-fire", action="store_true", help="the world without a fire")
    r.add_argument("--at", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="camera position, ENU world metres (z above the world floor)")
    r.add_argument("--agl", action="store_true", help="read Z of --at as metres above the ground")
    r.add_argument("--yaw", type=float, default=None, metavar="DEG", help="body yaw, NED heading")
    r.add_argument("--tilt", type=float, default=None, metavar="DEG", help="gimbal tilt below the horizon, 0..90")
    r.add_argument("--looking-at", action="store_true",
                   help="place the camera --distance m from the fire, --altitude m above the ground, "
                        "from --bearing, aimed at the flames (fills in --at/--yaw/--tilt)")
    r.add_argument("--distance", type=float, default=50.0, help="with --looking-at: horizontal distance (m)")
    r.add_argument("--altitude", type=float, default=30.0, help="with --looking-at: height above ground (m)")
    r.add_argument("--bearing", type=float, default=None,
                   help="with --looking-at: NED heading from the camera to the fire (default: from the "
                        "fire's base station)")
    r.add_argument("--t", type=float, default=0.0, help="simulated time (s): flicker and plume")
    r.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"),
                   help="image size (default: the scenario's nominal camera, 1920x1080)")
    r.add_argument("--hfov", type=float, default=None, help="horizontal field of view (deg)")
    r.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    r.add_argument("--degrade", choices=("blur", "glare", "dark", "bright"), default=None,
                   help="a limited-detection camera")

    m = sub.add_parser("map", help="draw the top-down map", description="Draw the top-down map.")
    common(m)
    m.add_argument("--site", type=int, default=None, metavar="S", help="highlight this fire site")
    m.add_argument("--size", type=int, default=800, help="map side in pixels")


class ToolError(ValueError):
    pass


def _world(args, site, fire=True):
    from d3arc.config import ConfigError, load
    from flight_sim.world import World

    overrides = list(args.overrides)
    try:
        config = load(args.scenario, overrides)
    except ConfigError as exc:
        raise ToolError(str(exc)) from exc
    n_sites, n_bs = config.world.fire_sites, config.world.base_station_sites
    if site is not None:
        if not 0 <= site < n_sites:
            raise ToolError(f"--site {site} is out of range: valid fire sites are 0..{n_sites - 1}")
        overrides.append(f"mission.fire_site={site}")
    if args.base_station is not None:
        if not 0 <= args.base_station < n_bs:
            raise ToolError(f"--base-station {args.base_station} is out of range: valid base-station sites "
                            f"are 0..{n_bs - 1}")
        overrides.append(f"mission.base_station_site={args.base_station}")
    if not fire:
        overrides.append("mission.fire_enabled=false")
    config = load(args.scenario, overrides)
    return config, World.from_config(config)


def _render(args) -> int:
    from flight_sim.camera import Camera, CameraPose, Degradation

    config, world = _world(args, args.site, fire=not args.no_fire)
    if args.looking_at:
        if world.fire is None and args.site is None:
            raise ToolError("--looking-at needs a fire site (--site S)")
        from flight_sim.world.world import make_fire
        target = world.fire or make_fire(world.fire_sites, args.site, config.world.fire_height_m, 0)
        bearing = args.bearing
        if bearing is None:
            b = world.base_station
            bearing = math.degrees(math.atan2(target.x - b[0], target.y - b[1]))
        x = target.x - args.distance * math.sin(math.radians(bearing))
        y = target.y - args.distance * math.cos(math.radians(bearing))
        lo, hi = world.bounds.lo, world.bounds.hi
        if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
            raise ToolError(f"--distance {args.distance:g} m from bearing {bearing:.0f} deg puts the camera at "
                            f"({x:.0f}, {y:.0f}), outside the world: valid x is {lo[0]:g}..{hi[0]:g} m, "
                            f"y {lo[1]:g}..{hi[1]:g} m")
        z = float(world.terrain_height(x, y)) + args.altitude
        aim = target.z + 0.4 * target.flame_height
        yaw = bearing if args.yaw is None else args.yaw
        tilt = math.degrees(math.atan2(z - aim, args.distance)) if args.tilt is None else args.tilt
        tilt = min(90.0, max(0.0, tilt)) if args.tilt is None else tilt
    else:
        if args.at is None or args.yaw is None or args.tilt is None:
            raise ToolError("give --at X Y Z --yaw DEG --tilt DEG, or --looking-at")
        x, y, z = args.at
        world.bounds.check((x, y, world.bounds.lo[2] if args.agl else z), "--at")
        if args.agl:
            z = float(world.terrain_height(x, y)) + z
        yaw, tilt = args.yaw, args.tilt
    if not 0.0 <= tilt <= 90.0:
        raise ToolError(f"--tilt {tilt:g} is out of range: valid tilt is 0..90 deg below the horizon")
    if not math.isfinite(yaw):
        raise ToolError(f"--yaw {yaw} is not a number: valid yaw is any heading in degrees")
    s = config.sensing
    w, h = args.size if args.size else (s.camera_width_px, s.camera_height_px)
    deg = {None: None, "blur": Degradation(blur_px=14, motion_blur_px=10), "glare": Degradation(glare=0.6),
           "dark": Degradation(exposure_ev=-1.8, noise=1.8), "bright": Degradation(exposure_ev=1.6)}[args.degrade]
    cam = Camera(world, w, h, args.hfov or s.camera_hfov_deg, s.camera_fps, deg, seed=args.seed)
    pose = CameraPose(float(x), float(y), float(z), float(yaw), float(tilt))
    frame = cam.render(pose, args.t)
    _write(args.output, frame.image)
    gt = world.fire_visibility(pose, w, h, cam.hfov_deg)
    print(f"{args.output}: {w}x{h} from ({x:.1f}, {y:.1f}, {z:.1f}) yaw {yaw % 360:.1f} tilt {tilt:.1f}; "
          f"fire {'none' if world.fire is None else f'site {world.fire.site} at {gt.distance:.0f} m'}, "
          f"in view {frame.fire_in_view}, occluded {frame.fire_occluded}, share {100 * frame.fire_share:.2f} %")
    return 0


def _map(args) -> int:
    from .mapview import draw_map

    _, world = _world(args, args.site)
    if not 100 <= args.size <= 4000:
        raise ToolError(f"--size {args.size} is out of range: valid map sizes are 100..4000 px")
    _write(args.output, draw_map(world, args.size))
    print(f"{args.output}: map of {len(world.fire_sites)} fire sites and {len(world.base_station_sites)} "
          f"base stations")
    return 0


def _write(path: str, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise ToolError(f"cannot write {path} (a .png path in an existing folder is expected)")


def run(args: argparse.Namespace) -> int:
    """Run the tool ``args.tool`` names (``flight-sim render|map ...`` parsed); the exit status."""
    try:
        return _render(args) if args.tool == "render" else _map(args)
    except (ToolError, ValueError) as exc:
        print(f"flight-sim {args.tool}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """``flight-sim`` with ``argv`` (``["render", ...]`` or ``["map", ...]``)."""
    from flight_sim.cli import main as flight_sim

    return flight_sim(argv)


if __name__ == "__main__":
    sys.exit(main())
