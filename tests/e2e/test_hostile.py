"""A flood of hostile messages on the roles' Zenoh keys during a real mission: the mission completes with
the same record as without it, every role logs a handful of lines per kind of rejected message, and the
RC's summary.json counts them by kind."""

from __future__ import annotations

import collections
import math
import re
import socket
import threading
import time

import msgpack
import pytest

pytestmark = pytest.mark.e2e

SEED = 3
OVERRIDES = ["mission.robots=1", "mission.time_limit_s=60", f"mission.seed={SEED}"]
MAX_MESSAGES = 4000
LINES_PER_KIND = 6      # the first line, then one per DROP_LOG_EVERY_S (10 s) of a mission of ~20-40 s wall


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hostile_messages(mission: str) -> list[tuple[str, bytes, str]]:
    """(key, payload, the kind the receiver counts it under, as ``<pattern>: <reason>``)."""
    from comms import messages as m
    from comms.keys import Keys

    k = Keys(mission)
    report = m.ReadinessReport(robot=0, timestep=99, position_m=(1.0, 2.0, 3.0), yaw_deg=0.0, gimbal_tilt_deg=0.0,
                               cpu_freq_ratio=1.0, distance_to_rc_m=1.0, bandwidth_hz=1.0, rate_bps=1.0, prev_scs=0.0,
                               prev_elapsed_s=0.0, decision="full", scs=0.99, motion_s=0.0, sensing_s=0.0,
                               computation_s=0.0, transmission_s=0.0, ready_at_s=0.0)
    cmd = m.MotionCommand(robot=0, timestep=99, position_m=(0.0, 0.0, 50.0), position_is_offset=True, yaw_deg=0.0,
                          yaw_is_offset=True, gimbal_tilt_deg=0.0)

    def env(src, dest, payload, t=1.0):
        return m.RadioEnvelope(src=src, dest=dest, seq=1, topic="state", payload=payload, sent_at_s=t,
                               delivered_at_s=t).encode()

    def wrong_version(msg):
        return msgpack.packb([m.MAGIC, msg.TYPE, msg.VERSION + 7, msg._wire_fields()])

    unknown = msgpack.packb([m.MAGIC, 777, 1, []])
    stop_other = m.MissionControl(command="stop", mission="intruder", reason="hostile").encode()
    end_other = m.MissionControl(command="terminate", mission="intruder", reason="hostile").encode()
    stop_nan = m.MissionControl(command="stop", mission=mission, at_s=math.nan).encode()
    stop_inf = m.MissionControl(command="stop", mission=mission, at_s=math.inf).encode()
    nan_grant = m.TimeGrant(epoch=10**9, t_s=math.nan, delivered={}).encode()
    out = []
    for node in ("rc", "uav/0"):
        rx = k.radio_rx(node)
        out += [(rx, b"\x00garbage", f"{rx}: malformed"),
                (rx, unknown, f"{rx}: unknown-type"),
                (rx, report.encode(), f"{rx}: unexpected-type"),                   # not in an envelope
                (rx, wrong_version(m.RadioEnvelope(src="uav/0", dest=node, seq=1, topic="x", payload=b"",
                                                   sent_at_s=0.0)), f"{rx}: wrong-version"),
                (rx, env("uav/0", "uav/5", report.encode()), f"{rx}: wrong-address"),
                (rx, env("rc" if node != "rc" else "uav/0", node, (cmd if node != "rc" else report).encode(), math.nan),
                 f"{rx}: non-finite"),
                (k.clock_grant(node), nan_grant, f"{k.clock_grant(node)}: non-finite")]
    out += [(k.control(), b"\xc1", f"{k.control()}: malformed"),
            (k.control(), stop_other, f"{k.control()}: wrong-mission"),
            (k.control(), end_other, f"{k.control()}: wrong-mission"),
            (k.control(), stop_nan, f"{k.control()}: non-finite"),
            (k.control(), stop_inf, f"{k.control()}: non-finite"),
            (k.control(), cmd.encode(), f"{k.control()}: unexpected-type"),
            (k.clock(), b"garbage", f"{k.clock()}: malformed"),
            # flight-sim's keys: a robot this mission does not have, a sender on another's key.
            (k.radio_tx("uav/7"), env("uav/7", "rc", report.encode()), f"{k.radio_tx_all()}: unknown-robot"),
            (k.radio_tx("uav/0"), env("uav/3", "rc", report.encode()), f"{k.radio_tx_all()}: wrong-sender"),
            (k.clock_request("uav/7"), m.TimeRequest(participant="uav/7", epoch=0, until_s=1.0, wake_on_message=False,
                                                     sent=0, received=0).encode(),
             f"{k.clock_requests()}: not-a-participant"),
            (k.clock_request("uav/7"), m.TimeRequest(participant="uav/0", epoch=10**6, until_s=1e6,
                                                     wake_on_message=False, sent=0, received=0).encode(),
             f"{k.clock_requests()}: wrong-sender")]
    return out


def flood(port: int, mission: str, stop: threading.Event, sent: collections.Counter) -> None:
    from comms.session import open_client

    session = open_client(port)
    try:
        msgs = hostile_messages(mission)
        while not stop.is_set() and sum(sent.values()) < MAX_MESSAGES:
            for key, payload, kind in msgs:
                session.put(key, payload)
                sent[kind] += 1
            time.sleep(0.05)
    finally:
        session.close()


DROP_LINE = re.compile(r"dropped (?:message|\d+ messages) on (\S+): ([\w-]+)")


def drop_lines(text: str) -> collections.Counter:
    return collections.Counter(f"{m.group(1)}: {m.group(2)}" for m in DROP_LINE.finditer(text))


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, stub_env, e2e):
    out = tmp_path_factory.mktemp("calm")
    result = e2e.d3arc_run(out, OVERRIDES, stub_env)
    assert result.returncode == 0, result.stdout[-3000:]
    return out


def test_a_hostile_flood_leaves_the_mission_and_its_record_alone(tmp_path, stub_env, e2e, baseline):
    from d3arc.config import load

    mission = load(None, OVERRIDES).mission.name
    port = free_port()
    stop, sent = threading.Event(), collections.Counter()
    fuzzer = threading.Thread(target=flood, args=(port, mission, stop, sent), daemon=True)
    fuzzer.start()
    try:
        result = e2e.d3arc_run(tmp_path, OVERRIDES, stub_env, "--zenoh-port", str(port))
    finally:
        stop.set()
        fuzzer.join(30)
    console = result.stdout
    assert result.returncode == 0, console[-3000:]
    assert sum(sent.values()) >= 1000, sent          # a few thousand reached the roles' keys
    summary = e2e.summary(tmp_path)
    assert summary["end_reason"] in ("time_limit", "success"), summary

    # The record: the same as the same seed gives without the flood (lockstep: byte for byte).
    assert (tmp_path / "mission.jsonl").read_bytes() == (baseline / "mission.jsonl").read_bytes()
    assert e2e.summary(baseline)["dropped_messages"] == {}      # a calm mission drops nothing

    # The RC's summary counts what the RC dropped, by kind.
    dropped = summary["dropped_messages"]
    rc_kinds = {kind for _, _, kind in hostile_messages(mission)
                if "/uav/0" not in kind and "radio/tx" not in kind and "clock/req" not in kind}
    assert rc_kinds <= dropped.keys(), (sorted(rc_kinds - dropped.keys()), dropped)
    for kind in rc_kinds:
        assert 0 < dropped[kind] <= sent[kind] * (2 if kind.endswith("wrong-mission") else 1), kind

    # A handful of lines per kind in every role's log and on the console, not one per message.
    logs = {p.name: p.read_text(errors="replace") for p in (tmp_path / "logs").glob("*.log")}
    for name, text in [*logs.items(), ("console", console)]:
        lines = drop_lines(text)
        assert all(n <= LINES_PER_KIND for n in lines.values()), (name, lines.most_common(5))
    agent = logs["uav-agent-0.log"]
    assert re.search(r"robot 0: \d+ messages dropped: .*control: wrong-mission x\d+", agent), agent[-2000:]
    assert f"{mission}/radio/rx/uav/0: wrong-address" in agent and "clock/grant/uav/0: non-finite" in agent
    sim = logs["flight-sim.log"]
    for kind in ("radio/tx/**: unknown-robot", "radio/tx/**: wrong-sender", "clock/req/**: not-a-participant",
                 "clock/req/**: wrong-sender"):
        assert kind in sim, (kind, sim[-2000:])
