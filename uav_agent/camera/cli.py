"""``uav-camera``: the camera service of drone I's companion computer (answers ``uav/<I>/frames``).

    uav-camera --id 0 --scenario field.toml --source 0                      # V4L2 /dev/video0
    uav-camera --id 0 --source "rtsp://192.168.144.25:8554/main.264" --mavlink udpin:0.0.0.0:14600
    uav-camera --id 0 --source clip.mp4 --set sensing.camera_fps=10         # a video file, played live

Frames are captured at the scenario's ``sensing.camera_fps``, resized to ``sensing.render_width_px`` x
``render_height_px``, and stamped with the pose from vehicle I's MAVLink telemetry (system id I+1
unless ``--sysid``). Exit status: 0 stopped (Ctrl-C, SIGTERM), 1 configuration error, 2 the camera
could not be opened, 3 any other failure (no Zenoh router, the MAVLink port taken); each with one line
saying why. A source that ends later (a video's end, a camera unplugged) is logged, and the windows it
can no longer serve are refused; the service goes on serving what its buffer holds.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from d3arc.cli_options import add_verbosity_options, add_zenoh_port_option, log_level
from d3arc.config import ConfigError, add_scenario_options, load
from d3arc.geo import GeoFrame, world_origin

log = logging.getLogger("uav_agent.camera")

CONFIG_ERROR, NO_CAMERA, FAILURE = 1, 2, 3
MAVLINK_BASE_PORT = 14600   # vehicle I's telemetry for its camera: udp 14600+I (14540+I is the agent's)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uav-camera", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--id", type=int, required=True, help="robot index I (0..N-1): answers uav/I/frames")
    p.add_argument("--source", required=True,
                   help="camera: a V4L2 index or /dev/video*, a GStreamer pipeline, an rtsp:// URL, or a video file")
    p.add_argument("--mavlink", metavar="udpin:HOST:PORT",
                   help=f"where the vehicle's telemetry arrives (default udpin:0.0.0.0:<{MAVLINK_BASE_PORT}+I>)")
    p.add_argument("--sysid", type=int, help="the vehicle's MAVLink system id (default I+1)")
    p.add_argument("--buffer-s", type=float, default=30.0, help="seconds of captures kept for past windows")
    p.add_argument("--max-ahead-s", type=float, default=120.0, help="how far ahead a window may end")
    p.add_argument("--telemetry-age-s", type=float, default=1.0,
                   help="a frame's pose must come from telemetry within this many seconds of its capture")
    p.add_argument("--open-timeout-s", type=float, default=10.0, help="give up opening the camera after this")
    add_scenario_options(p)
    add_zenoh_port_option(p, default="7447; D3ARC_ZENOH_CONNECT overrides")
    add_verbosity_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=log_level(args),
                        format=f"%(asctime)s camera/{args.id} %(levelname)s %(name)s: %(message)s")
    try:
        config = load(args.scenario, args.overrides)
    except ConfigError as exc:
        print(f"uav-camera: {exc}", file=sys.stderr)
        return CONFIG_ERROR
    from .telemetry import parse_udp

    problem = None
    if not 0 <= args.id < config.mission.robots:
        problem = f"--id {args.id} is outside 0..{config.mission.robots - 1} (mission.robots)"
    elif not (args.buffer_s > 0 and args.max_ahead_s >= 0 and args.telemetry_age_s > 0 and args.open_timeout_s > 0):
        problem = "--buffer-s, --telemetry-age-s and --open-timeout-s must be positive, --max-ahead-s not negative"
    try:
        host, port = parse_udp(args.mavlink or f"udpin:0.0.0.0:{MAVLINK_BASE_PORT + args.id}")
    except ValueError as exc:
        problem = problem or str(exc)
    if problem:
        print(f"uav-camera: {problem}", file=sys.stderr)
        return CONFIG_ERROR
    return _serve(args, config, host, port)


def _serve(args, config, host: str, port: int) -> int:
    from comms.keys import Keys
    from comms.messages import DROPS
    from comms.session import open_client, DEFAULT_PORT

    from .capture import CameraOpenError, CaptureLoop, FrameBuffer, open_capture, parse_source
    from .service import CameraService
    from .telemetry import PoseListener

    s = config.sensing
    size, fps = (s.render_width_px, s.render_height_px), s.camera_fps
    try:
        source = parse_source(args.source)
        cap, first = open_capture(source, args.open_timeout_s, fps, size)
    except CameraOpenError as exc:
        print(f"uav-camera: {exc}", file=sys.stderr)
        return NO_CAMERA
    stopping = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    entities, session, poses, loop = [], None, None, None
    try:
        poses = PoseListener(host, port, args.sysid or args.id + 1, GeoFrame(*world_origin(config.world)))
        buffer = FrameBuffer(args.buffer_s, 1.0 / fps)
        loop = CaptureLoop(cap, first, source, buffer, fps, size)
        session = open_client(args.zenoh_port or DEFAULT_PORT)
        service = CameraService(args.id, buffer, poses, fps, max_ahead_s=args.max_ahead_s,
                                max_telemetry_age_s=args.telemetry_age_s)
        key = Keys(config.mission.name).frames(args.id)
        entities.append(service.declare(session, key))
        poses.start()
        loop.start()
        log.info("serving %s: %s (%s) at %g fps, %dx%d, %g s buffered; telemetry of system %d on %s",
                 key, source.text, source.kind, fps, size[0], size[1], args.buffer_s, poses.sysid, poses.address)
        while not stopping.wait(0.5):
            pass
        log.info("stopping: %d windows served; %s", service.served, DROPS.totals_line())
        return 0
    except KeyboardInterrupt:
        return 0
    except (OSError, ConnectionError) as exc:
        print(f"uav-camera: {exc}", file=sys.stderr)
        return FAILURE
    finally:
        for e in entities:
            e.undeclare()
        for worker in (loop, poses):
            if worker is not None:
                worker.stop()
        if loop is None or not loop.is_alive():
            cap.release()
        if session is not None:
            session.close()


if __name__ == "__main__":
    sys.exit(main())
