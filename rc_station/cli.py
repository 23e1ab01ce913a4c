"""``rc-station [--scenario FILE] [--set k=v ...] [--mission NAME] [--out DIR] [--zenoh-port P] [-v|-q]``:
the remote controller."""

from __future__ import annotations

import _thread
import argparse
import logging
import signal
import sys
from pathlib import Path

from d3arc.cli_options import add_verbosity_options, add_zenoh_port_option, log_level, mission_out_dir
from d3arc.config import ConfigError, add_scenario_options, load
from d3arc.decision import needs_networks, rc_policy
from d3arc.decision.rfnn import NETWORKS_DIR, NetworkFileError
from d3arc.metrics import false_positive_word

# The strategy of the default scenario while no trained networks ship.
DEFAULT_STRATEGY_NOTE = "ch-rbs"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rc-station", description="The D3ARC remote controller (RC) of one mission.")
    add_scenario_options(p)
    p.add_argument("--mission", metavar="NAME", help="mission name (the Zenoh key namespace); overrides mission.name")
    p.add_argument("--out", metavar="DIR",
                   help="where mission.jsonl and summary.json go (default: out/<mission name>-<seed>)")
    p.add_argument("--models", metavar="DIR", default=str(NETWORKS_DIR),
                   help="trained RFNNs and reward normaliser for d3arc/d3ar (default: the shipped ones)")
    p.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep",
                   help="mission clock: lockstep with flight-sim's time master (simulation) or the wall clock "
                        "(real hardware)")
    # --port: this option's name before every command called it --zenoh-port.
    add_zenoh_port_option(p, default="7447; D3ARC_ZENOH_CONNECT overrides", old=("--port",))
    add_verbosity_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=log_level(args), format="rc-station: %(levelname)s %(name)s: %(message)s")
    overrides = list(args.overrides) + ([f"mission.name={args.mission}"] if args.mission else [])
    try:
        config = load(args.scenario, overrides)
    except ConfigError as exc:
        print(f"rc-station: bad scenario: {exc}", file=sys.stderr)
        return 2
    strategy = config.mission.strategy
    try:
        policy = rc_policy(strategy, config, args.models)
    except (NetworkFileError, FileNotFoundError) as exc:
        print(f"rc-station: cannot start: {exc}", file=sys.stderr)
        return 2
    try:
        import detectors
        detector = detectors.load("full")
    except FileNotFoundError as exc:
        print(f"rc-station: cannot start: the RC's remote detection needs the Full CNN: {exc}", file=sys.stderr)
        return 2
    note = " (the default until trained networks exist)" if strategy == DEFAULT_STRATEGY_NOTE else ""
    needs = f", networks from {args.models}" if needs_networks(strategy) else ""
    print(f"rc-station: mission {config.mission.name!r}, {config.mission.robots} robots, strategy {strategy}{note}"
          f"{needs}, seed {config.mission.seed}, time limit {config.mission.time_limit_s:g} s", file=sys.stderr)

    from comms.clock import LockstepClock, WallClock
    from comms.keys import Keys
    from comms.session import DEFAULT_PORT, open_client

    from .station import RcStation

    out_dir = Path(args.out) if args.out else mission_out_dir(config)
    session = open_client(args.zenoh_port or DEFAULT_PORT)
    keys = Keys(config.mission.name)
    clock = LockstepClock(session, keys, "rc") if args.clock == "lockstep" else WallClock(session, keys, "rc")
    station = RcStation(config, clock, session, out_dir, args.models, detector=detector, policy=policy,
                        interrupt_main_on_stop=True)
    # A supervisor's SIGTERM ends the mission as "stopped" with its log and summary written, as Ctrl-C does.
    signal.signal(signal.SIGTERM, lambda *_: _thread.interrupt_main())
    try:
        summary = station.run()
    except KeyboardInterrupt:
        summary = station.summary
    finally:
        station.close()
        clock.close()
        session.close()
    if summary:
        print(f"rc-station: mission ended: {summary['end_reason']}, success {summary['success']}, "
              f"false positive {false_positive_word(summary)}, duration {summary['mission_duration_s']:.1f} s; wrote {out_dir}/mission.jsonl and summary.json",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    exit_process(main())
