"""``uav-agent``: one UAV agent process (the companion computer of one drone).

    uav-agent --id 0                                   # flight-sim vehicle 0, PX4 flavour, lockstep clock
    uav-agent --id 1 --flavour ardupilot --autopilot tcpout://127.0.0.1:5760
    uav-agent --id 0 --autopilot serial:///dev/ttyACM0:921600 --clock wall --rc-position 250,40,12

Exit status: 0 when the mission ended (terminated by the RC, or the mission clock stopped), 1 on a
configuration error (a vehicle whose home is not in the scenario's world included), 2 when the
autopilot could not be brought to the mission altitude, 4 when the vehicle disarmed in flight on its
own (a crash: the robot is out, the mission goes on without it), 5 when the vehicle has no gimbal
(found before arming), 3 on any other failure (no Zenoh router among them; the message says which step
and why). Each ends with one line saying why (``exits.py``).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import logging
import signal
import sys

from d3arc.cli_options import add_verbosity_options, add_zenoh_port_option, log_level
from d3arc.config import ConfigError, add_scenario_options, load
from d3arc.config.keys import KEY_FIELD, signing_keys
from d3arc.decision.rfnn import NETWORKS_DIR, NetworkFileError
from d3arc.geo import world_origin

from . import exits
from .autopilot import FLAVOURS, AutopilotError, NoGimbal, VehicleDown, default_url, open_link
from .geo import HomeOutsideWorld, LocalFrame, check_home_in_world

log = logging.getLogger("uav_agent")


def _vector(text: str) -> tuple[float, float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("expected x,y,z in metres")
    return parts[0], parts[1], parts[2]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uav-agent", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--id", type=int, required=True, help="robot index I (0..N-1); node uav/I")
    p.add_argument("--autopilot", metavar="URL", help="MAVSDK connection URL (default udpin://0.0.0.0:<14540+I>)")
    p.add_argument("--flavour", choices=sorted(FLAVOURS), default="px4", help="autopilot flavour (default px4)")
    p.add_argument("--sysid", type=int, help="MAVLink system id of the autopilot (default I+1 with the default "
                                             "URL, else the first autopilot heard)")
    add_scenario_options(p)
    p.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep",
                   help="mission clock: lockstep with flight-sim's time master (simulation) or the wall clock")
    add_zenoh_port_option(p, default="7447; D3ARC_ZENOH_CONNECT overrides")
    p.add_argument("--rc-position", type=_vector, metavar="X,Y,Z",
                   help="the RC's (base station's) world ENU position in metres, for the distance and rate")
    p.add_argument("--models", default=str(NETWORKS_DIR),
                   help="folder of trained networks (d3arc/d3ar strategies; default: the shipped ones)")
    add_verbosity_options(p)
    return p


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=log_level(args),
                        format=f"%(asctime)s uav/{args.id} %(levelname)s %(name)s: %(message)s")
    logging.getLogger("mavsdk").setLevel(logging.WARNING)
    try:
        config = load(args.scenario, args.overrides)
    except ConfigError as exc:
        print(f"uav-agent: {exc}", file=sys.stderr)
        return exits.CONFIG_ERROR
    if not 0 <= args.id < config.mission.robots:
        print(f"uav-agent: --id {args.id} is outside 0..{config.mission.robots - 1} (mission.robots)",
              file=sys.stderr)
        return exits.CONFIG_ERROR
    try:
        # Read before anything starts, so that a bad key file is a configuration error; never logged.
        args.signing_key = _signing_key(config, _sysid(args))
    except ConfigError as exc:
        print(f"uav-agent: {exc}", file=sys.stderr)
        return exits.CONFIG_ERROR
    # SIGTERM (the mission supervisor, Ctrl-C in a terminal) ends the agent through the same path.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return run(args, config)
    except KeyboardInterrupt:
        log.info("interrupted")
        return exits.OK


def _sysid(args) -> int | None:
    """The vehicle's system id: --sysid, else robot id + 1 on the default URL (None: found at connect)."""
    return args.sysid if args.sysid is not None else (args.id + 1 if args.autopilot is None else None)


def _signing_key(config, sysid: int | None) -> bytes | None:
    """This vehicle's MAVLink signing key from the scenario's key file (None: signing off)."""
    keys = signing_keys(config)
    if keys is None:
        return None
    if sysid is None and not keys.single_key:   # which vehicle's? a single key needs no answer
        raise ConfigError(keys.path, KEY_FIELD, "a key per vehicle needs the vehicle's system id (--sysid)")
    return keys.for_sysid(sysid or 0)


def _land_if_flying(vehicle, link) -> None:
    """A start-up that failed after arming (a take-off, a command after it) must not leave the vehicle
    in the air, hovering in the mode that follows setpoints: it lands where it is."""
    if not link.armed:
        return
    log.warning("landing the vehicle where it is")
    try:
        vehicle.call(link.land(timeout_s=120.0), 180.0)
    except Exception as exc:   # the link may be what failed: say so, the process ends anyway
        log.error("could not land the vehicle: %s", exc)


def run(args, config) -> int:
    # Imported here so that --help and configuration errors answer without loading Zenoh and MAVSDK.
    from comms.clock import ClockStopped, LockstepClock, WallClock
    from comms.keys import Keys, uav_node
    from comms.session import DEFAULT_PORT, open_client
    from d3arc.decision import needs_networks, robot_policy

    from .agent import Agent, onboard_detectors
    from .motion import Vehicle
    from .runner import LinkRunner
    from .sensing import CameraUnavailable, ZenohCamera

    try:
        # Before anything connects: a robot without its networks must not take off.
        if needs_networks(config.mission.strategy):
            robot_policy(config.mission.strategy, config, args.models)
    except (NetworkFileError, FileNotFoundError) as exc:
        log.error("cannot start: %s", exc)
        return exits.FAILURE
    # The CNNs load (torch and both networks: seconds of CPU) while the link connects, which mostly
    # waits for the vehicle; they are in hand before the robot arms, or it does not take off.
    loader = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="cnn-loader")
    loading = loader.submit(onboard_detectors, config, args.id)
    loader.shutdown(wait=False)
    url = args.autopilot or default_url(args.id)
    sysid = _sysid(args)
    runner = LinkRunner()
    try:
        link = open_link(args.flavour, url, system_id=sysid, signing_key=getattr(args, "signing_key", None),
                         default_half_fov_deg=180.0 / config.sensing.lidar_count)
    except AutopilotError as exc:   # signing asked for on a URL that cannot sign
        log.error("%s", exc)
        return exits.CONFIG_ERROR
    origin = world_origin(config.world)
    size = (config.world.size_x_m, config.world.size_y_m)

    def home_in_world(lk) -> None:
        # Before arming (wait_healthy): a vehicle far from the scenario's world would fly to targets
        # thousands of kilometres off.
        check_home_in_world(LocalFrame.from_home(lk.home, origin), lk.home, size, origin)

    link.preflight_checks.append(home_in_world)
    session = clock = agent = detectors = None
    try:
        try:
            runner.call(link.connect())
        except AutopilotError as exc:
            log.error("%s", exc)
            return exits.NO_TAKEOFF
        try:
            detectors = loading.result()
        except FileNotFoundError as exc:
            log.error("cannot start: %s", exc)
            return exits.FAILURE
        keys = Keys(config.mission.name)
        try:
            session = open_client(args.zenoh_port or DEFAULT_PORT)
        except ConnectionError as exc:   # the vehicle is connected, not armed: nothing to undo
            log.error("cannot start: %s", exc)
            return exits.FAILURE
        node = uav_node(args.id)
        lockstep = args.clock == "lockstep"
        clock = LockstepClock(session, keys, node) if lockstep else WallClock(session, keys, node)
        vehicle = Vehicle(runner, link, clock, range_period_s=1.0 / config.sensing.lidar_rate_hz)
        # On the wall clock a real camera (uav-camera) needs the agent's time to place the window's t0.
        camera = ZenohCamera(session, keys, args.id, now=None if lockstep else clock.now)
        agent = Agent(config, args.id, vehicle, clock, session, camera,
                      rc_position_m=args.rc_position, models_dir=args.models, detectors=detectors,
                      world_origin=origin, lockstep=lockstep)
        try:
            agent.start(same_clock=lockstep)
        except NoGimbal as exc:
            log.error("%s: %s", exits.MEANING[exits.NO_GIMBAL], exc)
            return exits.NO_GIMBAL
        except HomeOutsideWorld as exc:
            log.error("%s: %s", exits.MEANING[exits.CONFIG_ERROR], exc)
            return exits.CONFIG_ERROR
        except RuntimeError as exc:   # AutopilotError, or no HOME_POSITION
            log.error("could not take off: %s", exc)
            _land_if_flying(vehicle, link)
            return exits.NO_TAKEOFF
        try:
            reason = agent.run()
        except VehicleDown as exc:
            # The process ends, so the RC and the other robots see this robot's token go and carry on;
            # the RC hears why first.
            log.error("robot %d %s%s", args.id, exits.OUT_OF_MISSION, exc)
            agent.leave(exits.out_reason(exits.CRASHED, str(exc)))
            return exits.CRASHED
        except (AutopilotError, CameraUnavailable) as exc:
            log.error("robot %d %s%s", args.id, exits.OUT_OF_MISSION, exc)
            agent.leave(exits.out_reason(exits.FAILURE, str(exc)))
            return exits.FAILURE
        log.info("mission over (%s)", reason)
        return exits.OK
    except ClockStopped as exc:
        log.info("%s: the agent stops", exc)
        return exits.OK
    except (AutopilotError, CameraUnavailable, FileNotFoundError) as exc:
        # FileNotFoundError: detector weights or trained networks missing, named in the message.
        log.error("%s", exc)
        return exits.FAILURE
    finally:
        if agent is not None:
            agent.close()
        if detectors is not None:
            # On every way out (a crash or failure too), so that what the CNNs cost is never lost.
            log.info("%s", detectors.usage())
        for closer in (lambda: clock.close() if clock is not None else None,
                       lambda: runner.call(link.close(), 10.0),
                       lambda: session.close() if session is not None else None):
            try:
                closer()
            except Exception as exc:  # the others must still be released
                log.debug("while closing: %s", exc)
        runner.close()


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    exit_process(main())
