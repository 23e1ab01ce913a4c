"""The robot loop of one agent against a real ``flight-sim`` vehicle, with a scripted RC on Zenoh.

Real: the flight-sim process (PX4 flavour, MAVLink on loopback), the autopilot link, Zenoh, the comms
radio and clocks, the decision core's time model, resources and CFA rules. Scripted: the RC (commands,
the remote result, a relayed call for aid) and the CNN confidences (no trained weights in this
checkout), and stage 2 (so that one run sees both an offload and an onboard window).

1. Wall clock (a Zenoh router and a camera stand-in of the test's own): take off, report ready, fly an
   RC command, offload (the RC answers 0.6), broadcast a CFA for that best-so-far SCS, join another
   robot's relayed call, fly an own CFA step at fv_CFA with s / fv_CFA sensing, leave on arrival, stop.
2. Lockstep with ``flight-sim --lockstep`` (its router, time master, link shaper and rendered camera
   frames): the transmission time is the shaper's charge at the rate the robot computed, the onboard
   time is the paper's T_computation, and two runs give the same mission times.
"""

from __future__ import annotations

import logging
import math
import threading

import cv2
import numpy as np
import pytest

from .agent_simproc import flight_sim

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(170)]

BASE, LISTEN, ZENOH = 34560, 34600, 37447
LOCKSTEP_BASE, LOCKSTEP_LISTEN, LOCKSTEP_ZENOH = 34565, 34605, 37448


class ScriptedDetectors:
    """Stands for the onboard CNNs: every frame gets confidence ``onboard``."""

    cap = None

    def __init__(self, onboard: float = 0.3):
        self.onboard = onboard

    def model(self, kind):
        return kind

    def detect(self, kind, frames):
        from uav_agent.sensing import Detection
        return Detection(kind, (self.onboard,) * len(frames), self.onboard)


class ScriptedPolicy:
    """Stage 2 by task: offload the first window, then detect on board with the quantized CNN."""

    name = "scripted"

    def __init__(self):
        self.calls = 0

    def choose(self, state, candidates, ctx):
        self.calls += 1
        return 0 if self.calls == 1 else 2


def test_agent_flies_commands_offloads_calls_and_answers_a_cfa(tmp_path, caplog):
    from comms.clock import WallClock
    from comms.keys import Keys
    from comms.messages import (Cfa, DetectionResult, Frame, MissionControl, MotionCommand, OffloadBatch,
                                ReadinessReport)
    from comms.session import open_client, open_router
    from d3arc.config import load
    from uav_agent.agent import Agent
    from uav_agent.autopilot import open_link
    from uav_agent.motion import Vehicle
    from uav_agent.runner import LinkRunner
    from uav_agent.sensing import ZenohCamera

    caplog.set_level(logging.INFO, logger="uav_agent")
    config = load(None, ["mission.robots=2", "mission.name=agenttest", "mission.strategy=ch-rbs",
                         "mission.altitude_m=25", "sensing.sensing_period_s=1.0", "mission.limited_detection_share=0"])
    keys = Keys("agenttest")
    with flight_sim(tmp_path, "--vehicles", "1", base_port=BASE, listen_port=LISTEN, speed=1.0):
        router = open_router(ZENOH)
        cam_session, rc_session, agent_session = open_client(ZENOH), open_client(ZENOH), open_client(ZENOH)
        jpeg = cv2.imencode(".jpg", np.full((90, 160, 3), 90, np.uint8))[1].tobytes()
        queries = []

        def on_query(q):
            params = dict(p.split("=", 1) for p in str(q.parameters).split(";") if p)
            t0, n = float(params["t0"]), int(params["n"])
            queries.append((t0, n))
            frames = tuple(Frame(jpeg, t0 + i / 11.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0)) for i in range(n))
            q.reply(q.key_expr, OffloadBatch(robot=0, timestep=0, frames=frames).encode())

        queryable = cam_session.declare_queryable(keys.frames(0), on_query)
        rc = WallClock(rc_session, keys, "rc")
        rc_token = rc_session.liveliness().declare_token(keys.presence("rc"))
        reports, broadcasts, offloads = [], [], []

        def rc_script():
            while True:
                d = rc.wait_for(None, 90.0)
                if d is None:
                    return
                m = d.msg
                if isinstance(m, OffloadBatch):
                    offloads.append(m)
                    rc.send("uav/0", "detection", DetectionResult(0, m.timestep, "rc", "full", (0.6,) * len(m.frames), 0.6))
                elif isinstance(m, Cfa):
                    broadcasts.append(m)
                elif isinstance(m, ReadinessReport):
                    reports.append(m)
                    x, y, z = m.position_m
                    if m.timestep == 0:
                        cmd = MotionCommand(0, 1, (x + 4.0, y, z + 1.0), False, 90.0, False, 30.0)
                        # Twice, as the RC answers a repeated report: it must be flown once.
                        rc.send("uav/0", "cmd", cmd)
                        rc.send("uav/0", "cmd", cmd)
                    elif m.timestep == 1:
                        # Robot 1 (not flying here) called for aid 35 m north; the RC relays it.
                        rc.send("uav/0", "cfa", Cfa(sender=1, timestep=1, position_m=(x, y + 35.0, z), yaw_deg=0.0,
                                                    confidence=0.7))
                        rc.send("uav/0", "cmd", MotionCommand(0, 2, (x, y, z), False, 90.0, False, 30.0))
                    elif not m.in_cfa and m.timestep >= 2:
                        rc.send("*", "control", MissionControl("terminate", "agenttest", "scripted end", 0.0, True))
                        return

        rc_thread = threading.Thread(target=rc_script, daemon=True)
        rc_thread.start()
        runner = LinkRunner()
        link = open_link("px4", f"udpin://127.0.0.1:{BASE}", system_id=1)
        clock = None
        try:
            runner.call(link.connect(), 30)
            clock = WallClock(agent_session, keys, "uav/0")
            agent = Agent(config, 0, Vehicle(runner, link, clock), clock, agent_session,
                          ZenohCamera(agent_session, keys, 0), rc_position_m=None, detectors=ScriptedDetectors(),
                          lockstep=False)
            agent.policy = ScriptedPolicy()
            agent.start(same_clock=False)
            reason = agent.run()
            agent.close()
        finally:
            if clock is not None:
                clock.close()
            runner.call(link.close(), 10)
            runner.close()
            rc_thread.join(5)
            queryable.undeclare()
            rc_token.undeclare()
            rc.close()
            for s in (cam_session, rc_session, agent_session, router):
                s.close()

    assert reason.startswith("terminate")
    first = reports[0]
    assert first.timestep == 0

    moved = reports[1]
    assert moved.timestep == 1 and moved.decision == "offload" and moved.scs == pytest.approx(0.6)
    # 4 m east and 1 m up at 5 / 2 m/s, with a 90-degree turn: a few seconds on the clock.
    assert 1.5 < moved.motion_s < 15.0
    assert math.dist(moved.position_m, (first.position_m[0] + 4.0, first.position_m[1], first.position_m[2] + 1.0)) < 0.8
    assert moved.yaw_deg == pytest.approx(90.0, abs=5.0) and moved.gimbal_tilt_deg == pytest.approx(30.0, abs=2.0)
    assert moved.sensing_s == pytest.approx(1.0) and moved.transmission_s >= 0.0 and moved.computation_s == 0.0
    assert offloads[0].timestep == 1 and len(offloads[0].frames) == 11
    assert offloads[0].charged_bytes == 11 * config.sensing.frame_size_bytes
    # 0.6 is this robot's best so far, in [eta_cfa, eta_min): it called for aid where it sensed it.
    assert [(c.sender, c.timestep) for c in broadcasts] == [(0, 1)]
    assert broadcasts[0].confidence == pytest.approx(0.6)

    # Then it answered robot 1's call: own steps in CFA, onboard (quantized), half the window.
    cfa_steps = [r for r in reports[2:] if r.sensing_s == pytest.approx(0.5)]
    assert cfa_steps, [(r.timestep, r.in_cfa, r.sensing_s) for r in reports]
    assert all(r.decision == "quantized" and r.computation_s > 0.0 for r in cfa_steps)
    # The window of a CFA step has s / fv_CFA worth of frames; T_computation is the paper's for them.
    assert (queries[-1][1]) == round(11 * 0.5)
    last = reports[-1]
    assert not last.in_cfa and last.timestep >= 2
    assert math.dist(last.position_m, (moved.position_m[0], moved.position_m[1] + 35.0, moved.position_m[2])) <= 30.0
    ids = [r.timestep for r in reports]
    assert ids == sorted(set(ids)), ids
    assert "command for timestep 1 again: flown already" in caplog.text


def _lockstep_mission(tmp_path):
    """One run of the agent on the lockstep clock of ``flight-sim --lockstep``; (reason, reports, offloads, config)."""
    from comms.clock import LockstepClock
    from comms.keys import Keys
    from comms.messages import DetectionResult, MissionControl, MotionCommand, OffloadBatch, ReadinessReport
    from comms.session import open_client
    from d3arc.config import load
    from flight_sim.world.world import World
    from uav_agent.agent import Agent
    from uav_agent.autopilot import open_link
    from uav_agent.motion import Vehicle
    from uav_agent.runner import LinkRunner
    from uav_agent.sensing import ZenohCamera

    overrides = ["mission.robots=1", "mission.name=agentlock", "mission.strategy=ch-rbs", "mission.altitude_m=25",
                 "sensing.sensing_period_s=1.0", "mission.limited_detection_share=0"]
    config = load(None, overrides)
    keys = Keys("agentlock")
    base_station = tuple(float(c) for c in World.from_config(config).base_station[:3])
    sets = [a for o in overrides for a in ("--set", o)]
    with flight_sim(tmp_path, "--vehicles", "1", "--lockstep", "--zenoh-port", str(LOCKSTEP_ZENOH), *sets,
                    base_port=LOCKSTEP_BASE, listen_port=LOCKSTEP_LISTEN, speed=1.0):
        runner = LinkRunner()
        link = open_link("px4", f"udpin://127.0.0.1:{LOCKSTEP_BASE}", system_id=1)
        runner.call(link.connect(), 30)
        rc_session, agent_session = open_client(LOCKSTEP_ZENOH), open_client(LOCKSTEP_ZENOH)
        rc = LockstepClock(rc_session, keys, "rc")
        rc_token = rc_session.liveliness().declare_token(keys.presence("rc"))
        reports, offloads = [], []

        def rc_script():
            while True:
                d = rc.wait_for(None, 120.0)
                if d is None:
                    return
                m = d.msg
                if isinstance(m, OffloadBatch):
                    offloads.append((m, rc.now()))
                    rc.send("uav/0", "detection",
                            DetectionResult(0, m.timestep, "rc", "full", (0.1,) * len(m.frames), 0.1))
                elif isinstance(m, ReadinessReport):
                    reports.append((m, rc.now()))
                    x, y, z = m.position_m
                    if m.timestep < 2:
                        rc.send("uav/0", "cmd", MotionCommand(0, m.timestep + 1, (x + 3.0, y - 2.0, z), False,
                                                              45.0 * (m.timestep + 1), False, 20.0))
                    else:
                        rc.send("*", "control", MissionControl("terminate", "agentlock", "scripted end", rc.now(), True))
                        rc.sleep(1.0)
                        return

        rc_thread = threading.Thread(target=rc_script, daemon=True)
        rc_thread.start()
        clock = LockstepClock(agent_session, keys, "uav/0")
        try:
            vehicle = Vehicle(runner, link, clock, range_period_s=1.0 / config.sensing.lidar_rate_hz)
            agent = Agent(config, 0, vehicle, clock, agent_session,
                          ZenohCamera(agent_session, keys, 0), rc_position_m=base_station,
                          detectors=ScriptedDetectors(), lockstep=True)
            agent.policy = ScriptedPolicy()
            agent.start(same_clock=True)
            reason = agent.run()
            agent.close()
        finally:
            clock.close()
            rc_thread.join(10)
            rc_token.undeclare()
            rc.close()
            runner.call(link.close(), 10)
            runner.close()
            for s in (rc_session, agent_session):
                s.close()
    return reason, reports, offloads, config


def test_agent_in_lockstep_with_flight_sim_camera_and_shaped_link(tmp_path):
    """The same agent on the lockstep clock of ``flight-sim --lockstep`` (its router, time master, link
    shaper and camera), with a scripted RC that is a lockstep participant too: real rendered frames,
    a transmission time charged by the shaper, every duration on simulated time, and the same mission
    twice (the agent's mavlink_seq note lets no step start before the vehicle applied its packets)."""
    from d3arc.decision import window_transmission_time_s

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    reason, reports, offloads, config = _lockstep_mission(tmp_path / "a")
    again = _lockstep_mission(tmp_path / "b")[1]

    def trace(rs):
        return [(r.timestep, tuple(round(c, 3) for c in r.position_m), round(r.yaw_deg, 2), r.motion_s,
                 r.ready_at_s, r.transmission_s, r.computation_s, t) for r, t in rs]

    assert trace(reports) == trace(again)
    assert reason.startswith("terminate")
    (ready, t_ready), (first, t_first), (second, _) = reports[:3]
    assert ready.timestep == 0 and first.timestep == 1 and second.timestep == 2
    # The report reached the RC at the time the robot stamped it ready, plus the shaped uplink's delay.
    assert t_first >= first.ready_at_s
    assert first.decision == "offload" and first.scs == pytest.approx(0.1)
    batch, t_batch = offloads[0]
    assert len(batch.frames) == 11 and all(len(f.jpeg) > 1000 for f in batch.frames)
    # The window's frames were taken one camera period apart from the start of sensing.
    times = [f.sim_time_s for f in batch.frames]
    assert times[1] - times[0] == pytest.approx(1.0 / 11.0, abs=1e-6)
    # The shaper charged the window at the link rate the robot itself computed for its state.
    expected = window_transmission_time_s(config, first.rate_bps)
    assert first.transmission_s == pytest.approx(expected, rel=0.02, abs=0.005)
    assert second.decision == "quantized" and second.computation_s == pytest.approx(
        11 * config.cv.quantized_gflops * 1e9 / (8 * 6 * second.cpu_freq_ratio * config.compute.cpu_freq_max_hz),
        rel=1e-6)
    # Sensing took exactly s of mission time between the move and the detection.
    assert first.sensing_s == pytest.approx(1.0)
