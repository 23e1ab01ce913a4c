"""A long-run fuzzer (issue 22): hostile messages on every key the roles listen to, during a real mission.

    .venv/bin/python benchmarks/fuzz_mission.py                        # 1 robot, 60 s, 10^4 messages, seed 3
    .venv/bin/python benchmarks/fuzz_mission.py --messages 100000 --seed 5 --json
    .venv/bin/python benchmarks/fuzz_mission.py --exclude forged-stop --exclude forged-grant --exclude replay

Runs the mission twice through ``launcher.mission.MissionRun`` (as ``d3arc run`` does): calm, then with a
client of the mission's router that puts (and, on the camera keys, queries) hostile messages of every kind
in KINDS, paced over the mission's wall time once its clock runs. Prints the messages sent by kind, whether
the mission completed, whether its mission.jsonl equals the calm run's byte for byte, the peak RSS of every
role (sampled from /proc every 0.5 s, with the first sample beside it, so growth shows) and the RC's
``dropped_messages``. Kinds in MAY_CHANGE_RECORD are well-formed messages on the key their real sender
uses: without TLS and the access control (comms/README.md) nothing in their content tells them apart, so
they may change the record, and are expected to.
"""

from __future__ import annotations

import argparse
import collections
import io
import json
import logging
import math
import os
import random
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAGE = os.sysconf("SC_PAGE_SIZE")
REPLAY_RECORD_S = 2.0     # wall seconds of radio traffic recorded for the replay
# Well-formed messages on the key their real sender uses: only the ACL refuses them (why, by kind).
MAY_CHANGE_RECORD = {
    "forged-stop": "a stop for this mission on the real control key ends the mission (the RC's own command)",
    "forged-grant": "a TimeGrant on the real clock keys with a later epoch and finite time moves a participant's clock",
    "forged-envelope": "a well-formed envelope on a real sender's key is charged airtime and counted as delivered, "
                       "though its content (NaN, inf, a robot id out of range) is refused",
    "replay": "an envelope recorded earlier is a real one: re-sent on radio/tx it is charged and delivered again",
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_by_group() -> collections.Counter:
    """Resident bytes of every process group (a role's processes summed), from one pass over /proc."""
    total: collections.Counter = collections.Counter()
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                after = f.read().rsplit(")", 1)[1].split()   # the fields after the command name
        except OSError:
            continue
        total[int(after[2])] += int(after[21]) * PAGE      # pgrp (field 5), rss in pages (field 24)
    return total


class Hostile:
    """The hostile messages of one mission: ``next(kind)`` -> (key, payload) to put, or (key, parameters)
    to query for ``frames-*`` kinds. Seeded, so that a run can be repeated."""

    def __init__(self, mission: str, robots: int, seed: int):
        from comms import messages as m
        from comms.keys import Keys, uav_node

        self.m, self.k, self.rng = m, Keys(mission), random.Random(seed)
        self.other = Keys("intruder")
        self.robots = robots
        self.nodes = ["rc", *(uav_node(i) for i in range(robots))]
        self.replay: list[tuple[str, bytes]] = []
        self.recorded = False
        self.clock_t, self.epoch = 0.0, 0
        k = self.k
        # Every key a role subscribes to or queries (comms/keys.py).
        self.keys = [k.control(), k.clock(), *(k.radio_rx(n) for n in self.nodes), *(k.radio_tx(n) for n in self.nodes),
                     *(k.clock_request(n) for n in self.nodes), *(k.clock_grant(n) for n in self.nodes)]

    # ----------------------------------------------------------------------------- building blocks
    def _node(self) -> str:
        return self.rng.choice(self.nodes)

    def _report(self, **kw):
        base = dict(robot=0, timestep=self.rng.randint(0, 99), position_m=(1.0, 2.0, 30.0), yaw_deg=0.0,
                    gimbal_tilt_deg=45.0, cpu_freq_ratio=1.0, distance_to_rc_m=100.0, bandwidth_hz=2e7, rate_bps=3e7,
                    prev_scs=0.0, prev_elapsed_s=0.0, decision="full", scs=0.5, motion_s=1.0, sensing_s=1.0,
                    computation_s=0.0, transmission_s=0.0, ready_at_s=1.0)
        return self.m.ReadinessReport(**{**base, **kw})

    def _cmd(self, **kw):
        base = dict(robot=0, timestep=self.rng.randint(0, 99), position_m=(0.0, 0.0, 50.0), position_is_offset=True,
                    yaw_deg=0.0, yaw_is_offset=True, gimbal_tilt_deg=45.0)
        return self.m.MotionCommand(**{**base, **kw})

    def _env(self, src: str, dest: str, inner: bytes, topic: str = "state", t: float = 1.0, seq: int = 1) -> bytes:
        return self.m.RadioEnvelope(src=src, dest=dest, seq=seq, topic=topic, payload=inner, sent_at_s=t,
                                    delivered_at_s=t).encode()

    def _valid(self) -> bytes:
        return self.rng.choice([self._report().encode(), self._cmd().encode(),
                                self.m.MissionControl(command="stop", mission="intruder").encode(),
                                self._env("uav/0", "rc", self._report().encode())])

    def _bad_number(self) -> float:
        return self.rng.choice([math.nan, math.inf, -math.inf])

    # ----------------------------------------------------------------------------- the kinds
    def random_bytes(self):
        return self.rng.choice(self.keys), self.rng.randbytes(self.rng.randint(0, 300))

    def truncated_msgpack(self):
        raw = self._valid()
        return self.rng.choice(self.keys), raw[:self.rng.randint(0, len(raw) - 1)]

    def oversized_msgpack(self):
        m, key = self.m, self.rng.choice(self.keys)
        return key, self.rng.choice([
            b"\xdd\xff\xff\xff\xff",                                  # an array header claiming 4 G items
            b"\xc6\x7f\xff\xff\xff" + b"\x00" * 16,                   # a 2 GB bin with 16 bytes of it
            # 300 KB, unpacked in full before the string seq refuses it (a well-formed one would be charged)
            msgpack.packb([m.MAGIC, 22, 1, ["uav/0", "rc", "1", "state", b"\x00" * 300_000, 1.0]]),
            msgpack.packb([m.MAGIC, 2, 1, [0] * 50_000]),              # a report with 50,000 fields
            b"\x91" * 10_000 + b"\x01",                              # 10,000 nested one-item arrays
        ])

    def wrong_type(self):
        m, node = self.m, self._node()
        return self.rng.choice([
            (self.k.radio_rx(node), self._report().encode()),                       # not in an envelope
            (self.k.control(), self._cmd().encode()),
            (self.k.clock(), m.MissionControl(command="stop", mission="intruder").encode()),
            (self.k.clock_grant(node), self._report().encode()),
            (self.k.radio_tx(node), msgpack.packb([m.MAGIC, 22, 1, [1, 2, 3, 4, 5, 6]])),   # ints for strings
            (self.k.radio_rx(node), msgpack.packb([m.MAGIC, 22, 1, [node, node, "1", "state", "x", "t"]])),
            (self.k.control(), msgpack.packb([m.MAGIC, 6, 1, ["launch", self.k.mission]])),  # no such command
        ])

    def wrong_version(self):
        msg = self.rng.choice([self._report(), self._cmd(), self.m.TimeGrant(epoch=1, t_s=1.0, delivered={})])
        return self.rng.choice(self.keys), msgpack.packb([self.m.MAGIC, msg.TYPE, msg.VERSION + self.rng.randint(1, 9),
                                                          msg._wire_fields()])

    def unknown_type(self):
        return self.rng.choice(self.keys), msgpack.packb([self.m.MAGIC, self.rng.randint(100, 10**6), 1, []])

    def non_finite(self):
        # NaN or inf in the envelope's or the clock's own times: refused before anything counts them.
        m, bad, node = self.m, self._bad_number(), self._node()
        return self.rng.choice([
            (self.k.radio_tx(node), self._env(node, "rc" if node != "rc" else "uav/0", self._report().encode(), t=bad)),
            (self.k.radio_rx(node), self._env("rc" if node != "rc" else "uav/0", node, self._cmd(yaw_deg=bad).encode(),
                                              "cmd", bad)),
            (self.k.clock_grant(node), m.TimeGrant(epoch=10**9, t_s=bad, delivered={}).encode()),
            (self.k.clock(), m.TimeGrant(epoch=10**9, t_s=bad, delivered={}).encode()),
            (self.k.clock_request(node), m.TimeRequest(participant=node, epoch=10**6, until_s=math.nan,
                                                        wake_on_message=False, sent=0, received=0).encode()),
            (self.k.control(), m.MissionControl(command="stop", mission=self.k.mission, at_s=bad).encode()),
        ])

    def forged_envelope(self):
        # Well-formed envelopes on a real sender's key with bad content (NaN or inf positions, targets and
        # times, robot ids out of range): the receiver refuses the content, but the shaper charges the
        # envelope's airtime and the receiver counts it as delivered, as it must for a real one.
        bad = self._bad_number()
        if self.rng.random() < 0.5:
            inner = self.rng.choice([self._report(position_m=(bad, 2.0, 30.0)), self._report(scs=bad),
                                     self._report(ready_at_s=bad), self._report(robot=self.rng.choice([7, -1, 2**40]))])
            return self.k.radio_tx("uav/0"), self._env("uav/0", "rc", inner.encode(), "state", self.clock_t)
        inner = self.rng.choice([self._cmd(position_m=(0.0, bad, 50.0)), self._cmd(yaw_deg=bad),
                                 self._cmd(speed_factor=bad), self._cmd(robot=99)])
        return self.k.radio_rx("uav/0"), self._env("rc", "uav/0", inner.encode(), "cmd", self.clock_t)

    def out_of_range_robot(self):
        i = self.rng.choice([self.robots, 7, 99, 2**31, -1])
        node = f"uav/{i}"
        m = self.m
        return self.rng.choice([
            (self.k.radio_tx(node), self._env(node, "rc", self._report(robot=i).encode())),
            (self.k.clock_request(node), m.TimeRequest(participant=node, epoch=0, until_s=1.0, wake_on_message=False,
                                                        sent=0, received=0).encode()),
            (self.k.clock_grant(node), m.TimeGrant(epoch=10**9, t_s=1.0, delivered={}).encode()),  # nobody's key
        ])

    def other_mission(self):
        m, o = self.m, self.other
        return self.rng.choice([
            (self.k.control(), m.MissionControl(command="stop", mission="intruder", reason="fuzz").encode()),
            (self.k.control(), m.MissionControl(command="terminate", mission="intruder").encode()),
            (o.control(), m.MissionControl(command="stop", mission="intruder").encode()),
            (o.radio_tx("uav/0"), self._env("uav/0", "rc", self._report().encode())),
            (o.clock(), m.TimeGrant(epoch=10**9, t_s=1e6, delivered={}).encode()),
        ])

    def forged_grant(self):
        # A later epoch and a time a little ahead of the real clock: well-formed, on the real keys.
        g = self.m.TimeGrant(epoch=self.epoch + self.rng.randint(1, 5), t_s=self.clock_t + self.rng.uniform(0.1, 5.0),
                             delivered={})
        return self.rng.choice([self.k.clock(), *(self.k.clock_grant(n) for n in self.nodes)]), g.encode()

    def forged_stop(self):
        return self.k.control(), self.m.MissionControl(command="stop", mission=self.k.mission, reason="fuzz",
                                                       at_s=self.clock_t).encode()

    def replay_(self):
        # Only once the recording is over: the first seconds' traffic, sent again later in the mission.
        return self.rng.choice(self.replay) if self.replay and self.recorded else None

    def frames_query(self):
        i = self.rng.choice([0, 0, 0, self.robots, 99])
        return self.k.frames(i), self.rng.choice([
            "t0=0;n=1000000000;fps=30", "t0=0;n=1001;fps=30", "t0=0;n=-5;fps=30", "t0=0;n=0;fps=30",
            "t0=nan;n=33;fps=30", "t0=inf;n=33;fps=30", "t0=0;n=33;fps=inf", "t0=0;n=33;fps=0", "t0=0;n=33;fps=1e9",
            "t0=1e308;n=33;fps=30", "t0=0;n=33", "n=33;fps=30", "garbage", "t0=x;n=y;fps=z", ";" * 1000,
            "t0=0;n=99999999999999999999999;fps=30",
        ])


# kind -> Hostile method; frames-* kinds are queries, every other a put.
KINDS = {
    "random-bytes": Hostile.random_bytes, "truncated-msgpack": Hostile.truncated_msgpack,
    "oversized-msgpack": Hostile.oversized_msgpack, "wrong-type": Hostile.wrong_type,
    "wrong-version": Hostile.wrong_version, "unknown-type": Hostile.unknown_type, "non-finite": Hostile.non_finite,
    "forged-envelope": Hostile.forged_envelope,
    "out-of-range-robot": Hostile.out_of_range_robot, "other-mission": Hostile.other_mission,
    "frames-window": Hostile.frames_query, "replay": Hostile.replay_, "forged-grant": Hostile.forged_grant,
    "forged-stop": Hostile.forged_stop,
}
# Sent once each, at the end: a forged stop is expected to end the mission, a forged grant to move clocks.
LAST = ("forged-grant", "forged-stop")


def fuzz(port: int, mission: str, robots: int, total: int, seed: int, kinds: list[str], stop: threading.Event,
         sent: collections.Counter, state: dict, rate: float) -> None:
    """Once the clock runs: record the radio for REPLAY_RECORD_S (for the replay) while putting ``total``
    messages at ``rate`` per s, the forged grant and stop last."""
    from comms.session import open_client

    while True:   # the router is flight-sim's: it may take longer to come up than one client's wait
        try:
            session = open_client(port)
            break
        except ConnectionError:
            if stop.is_set():
                return
    h = Hostile(mission, robots, seed)
    started = threading.Event()

    def on_clock(sample):
        try:
            g = h.m.decode_strict(sample.payload.to_bytes())
            h.clock_t, h.epoch = max(h.clock_t, g.t_s), max(h.epoch, g.epoch)
            state["grant_wall"] = time.monotonic()
        except Exception:   # our own forgeries come back here too
            pass
        started.set()

    def on_radio(sample):
        if time.monotonic() >= state.get("record_until", math.inf):
            h.recorded = True
        elif len(h.replay) < 2000 and hash(sample.payload.to_bytes()) not in ours:   # the roles' traffic only
            h.replay.append((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [session.declare_subscriber(h.k.clock(), on_clock),
            session.declare_subscriber(f"{h.k.root}/radio/**", on_radio)]
    pending = collections.deque()
    ours: set[int] = set()     # what this fuzzer put while it records, so that the replay is the roles' own
    try:
        while not started.wait(0.2):
            if stop.is_set():
                return
        state["record_until"] = time.monotonic() + REPLAY_RECORD_S   # the other kinds start at once
        body = [k for k in kinds if k not in LAST]
        last = [k for k in LAST if k in kinds]
        t0, n, turn = time.monotonic(), 0, 0
        while n < total and not stop.is_set():
            if n >= total - len(last):
                kind = last[n - (total - len(last))]
            else:
                kind, turn = body[turn % len(body)], turn + 1
            item = KINDS[kind](h)
            if item is None:       # a replay before the recording is over: the next kind instead
                stop.wait(0.0005)
                continue
            n += 1
            key, data = item
            if kind in LAST:   # sent while the mission clock still runs (a grant within the last second)?
                state.setdefault("last", {})[kind] = time.monotonic() - state.get("grant_wall", 0.0) < 1.0
            if kind == "frames-window":
                pending.append(session.get(f"{key}?{data}", timeout=2.0))
                while len(pending) > 64:    # keep the reply channels bounded: we do not read the answers
                    pending.popleft()
            else:
                if not h.recorded:
                    ours.add(hash(data))
                session.put(key, data)
            sent[kind] += 1
            if n % 500 == 0:
                state["progress"] = n
                ahead = n / rate - (time.monotonic() - t0) if rate > 0 else 0.0
                if ahead > 0:
                    stop.wait(ahead)
        state["progress"] = n
        state["recorded"] = len(h.replay)
    finally:
        for s in subs:
            s.undeclare()
        session.close()


def run_mission(config, out: Path, env: dict, port: int, wall_limit: float, on_start=None) -> dict:
    """One mission; returns its summary, exit status, wall time and each role's RSS (first, peak)."""
    from launcher.mission import MissionRun

    sink = io.StringIO()
    run = MissionRun(config, out, wall_limit_s=wall_limit, env=env, stdout=sink, stderr=sink, zenoh_port=port,
                     progress=False)
    rss: dict[str, list[int]] = {}
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            groups = rss_by_group()
            for role in list(run.roles):
                if role.process is not None and role.process.poll() is None and role.process.pid in groups:
                    first_peak = rss.setdefault(role.name, [groups[role.process.pid], 0])
                    first_peak[1] = max(first_peak[1], groups[role.process.pid])
            done.wait(0.5)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    if on_start:
        on_start()
    w0 = time.time()
    status = run.run()
    wall = time.time() - w0
    done.set()
    sampler.join(2)
    return {"status": status, "wall_s": wall, "summary": run.summary or {}, "rss": rss}


def weights_env(tmp: Path) -> tuple[dict, str]:
    """The shipped detector weights, or the seeded untrained stub of tests/e2e where they are missing."""
    from detectors.detector import weights_path

    if all(weights_path(k).is_file() for k in ("full", "quantized")):
        return {}, "shipped"
    sys.path.insert(0, str(ROOT / "tests" / "e2e"))
    from stub_weights import write_stub_weights

    folder = write_stub_weights(tmp / "weights")
    return {"PYTHONPATH": os.pathsep.join(p for p in (str(ROOT / "tests" / "e2e" / "stub_site"),
                                                      os.environ.get("PYTHONPATH", "")) if p),
            "D3ARC_TEST_WEIGHTS_DIR": str(folder)}, "untrained stub"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=10_000, help="hostile messages to send (default 10^4)")
    ap.add_argument("--seed", type=int, default=3, help="the mission's seed and the fuzzer's")
    ap.add_argument("--robots", type=int, default=1)
    ap.add_argument("--time-limit", type=float, default=60.0, help="mission time limit, simulated seconds")
    ap.add_argument("--rate", type=float, default=0.0,
                    help="messages per wall second at most (default 0: as fast as the client puts them)")
    ap.add_argument("--exclude", action="append", default=[], choices=sorted(KINDS), metavar="KIND",
                    help=f"a kind not to send (repeatable): {', '.join(KINDS)}")
    ap.add_argument("--only", action="append", default=[], choices=sorted(KINDS), metavar="KIND",
                    help="send only this kind (repeatable)")
    ap.add_argument("--calm-from", default=None, metavar="DIR",
                    help="a calm run's folder from an earlier call (its hostile/calm) instead of a new calm run")
    ap.add_argument("--wall-limit", type=float, default=600.0)
    ap.add_argument("--out", default=None, help="folder for the two missions (default: a temporary one)")
    ap.add_argument("--json", action="store_true", help="print one json line instead of the report")
    args = ap.parse_args(argv)
    # The mission's own clock watch runs in this process and hears the flood too: its drop lines are noise here.
    logging.getLogger("comms.messages").setLevel(logging.ERROR)

    from benchmarks.machine import describe
    from d3arc.config import load

    overrides = ["mission.strategy=ch-rbs", f"mission.robots={args.robots}",
                 f"mission.time_limit_s={args.time_limit:g}", f"mission.seed={args.seed}"]
    config = load(None, overrides)
    tmp = tempfile.TemporaryDirectory(prefix="fuzz-mission-")
    base = Path(args.out) if args.out else Path(tmp.name)
    env, weights = weights_env(Path(tmp.name))
    say = (lambda *_: None) if args.json else (lambda text: print(text, file=sys.stderr, flush=True))

    if args.calm_from:
        calm_dir = Path(args.calm_from)
        calm = {"summary": json.loads((calm_dir / "summary.json").read_text()), "rss": {}, "wall_s": 0.0}
    else:
        say(f"calm mission ({args.robots} robot(s), {args.time_limit:g} s, seed {args.seed}) ...")
        calm_dir = base / "calm"
        calm = run_mission(config, calm_dir, env, free_port(), args.wall_limit)
    kinds = [k for k in KINDS if k not in args.exclude and (not args.only or k in args.only)]
    port, stop, sent, state = free_port(), threading.Event(), collections.Counter(), {}
    fuzzer = threading.Thread(target=fuzz, daemon=True, args=(port, config.mission.name, args.robots, args.messages,
                                                              args.seed, kinds, stop, sent, state, args.rate))

    def progress() -> None:
        while not stop.wait(5.0):
            say(f"  hostile mission: {state.get('progress', 0)} of {args.messages} messages sent")

    say("hostile mission ...")
    threading.Thread(target=progress, daemon=True).start()
    hostile = run_mission(config, base / "hostile", env, port, args.wall_limit, on_start=fuzzer.start)
    stop.set()
    fuzzer.join(30)

    same = (base / "hostile" / "mission.jsonl").read_bytes() == (calm_dir / "mission.jsonl").read_bytes()
    s = hostile["summary"]
    completed = hostile["status"] == 0 and s.get("end_reason") in ("time_limit", "success")
    may_change = {k: why for k, why in MAY_CHANGE_RECORD.items() if sent.get(k)}
    late = [k for k, running in state.get("last", {}).items() if not running]
    result = {
        "machine": describe(), "weights": weights, "robots": args.robots, "time_limit_s": args.time_limit,
        "seed": args.seed, "messages": sum(sent.values()), "sent_by_kind": dict(sent),
        "replay_recorded": state.get("recorded", 0), "completed": completed, "end_reason": s.get("end_reason"),
        "calm_end_reason": calm["summary"].get("end_reason"), "exit_status": hostile["status"],
        "record_equals_calm": same, "may_change_record": may_change, "sent_after_the_clock_stopped": late,
        "wall_s": {"calm": round(calm["wall_s"], 1), "hostile": round(hostile["wall_s"], 1)},
        "rss_mib": {name: {"first": round(fp[0] / 2**20, 1), "peak": round(fp[1] / 2**20, 1),
                           "calm_peak": round(calm["rss"].get(name, [0, 0])[1] / 2**20, 1)}
                    for name, fp in sorted(hostile["rss"].items())},
        "dropped_messages": s.get("dropped_messages", {}),
    }
    if args.json:
        print(json.dumps(result, sort_keys=True))
        return 0 if completed or may_change else 1
    print(f"machine: {result['machine']}; weights {weights}")
    print(f"mission: {args.robots} robot(s), time limit {args.time_limit:g} s, seed {args.seed}; wall {result['wall_s']}")
    print(f"sent {result['messages']} hostile messages (replay drew on {result['replay_recorded']} recorded):")
    for kind in KINDS:
        if sent.get(kind):
            print(f"  {kind:20s} {sent[kind]:7d}")
    print(f"completed: {completed} (end {s.get('end_reason')}, calm run's {result['calm_end_reason']}, "
          f"exit status {hostile['status']})")
    print(f"mission.jsonl equals the calm run's: {same}")
    for kind, why in may_change.items():
        print(f"  may change it without TLS/ACL: {kind}: {why}")
    if late:
        print(f"  sent after the mission clock had stopped (no effect to expect): {', '.join(late)}")
    print("RSS per role, MiB (first sample -> peak; calm run's peak):")
    for name, r in result["rss_mib"].items():
        print(f"  {name:16s} {r['first']:7.1f} -> {r['peak']:7.1f}   (calm {r['calm_peak']:.1f})")
    dropped = result["dropped_messages"]
    print(f"RC's dropped_messages: {sum(dropped.values())} in {len(dropped)} kinds")
    for kind, n in sorted(dropped.items(), key=lambda kv: -kv[1]):
        print(f"  {n:7d}  {kind}")
    return 0 if completed or may_change else 1


if __name__ == "__main__":
    sys.exit(main())
