"""rc-station on the real comms bus on loopback: lockstep clock, shaped radio, liveliness."""

import socket
import threading

import cv2
import numpy as np
import pytest

from d3arc.channel import ChannelModel
from comms.clock import LockstepClock
from comms.keys import Keys
from comms.link import LinkShaper, fixed_positions
from comms.messages import (DetectionResult, Frame, MissionControl, MotionCommand, OffloadBatch, ReadinessReport,
                            RobotOut)
from comms.session import open_client, open_router
from comms.time_master import TimeMaster
from d3arc.config import load
from rc_station.station import RcStation


class FixedDetector:
    def __init__(self, p):
        self.p = p

    def predict(self, frames):
        return np.full(len(frames), self.p)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ready(robot, task, t, pos, scs=0.0, decision=""):
    return ReadinessReport(robot=robot, timestep=task, position_m=pos, yaw_deg=0.0, gimbal_tilt_deg=30.0,
                           cpu_freq_ratio=0.6, distance_to_rc_m=50.0, bandwidth_hz=20e6, rate_bps=60e6,
                           prev_scs=0.0, prev_elapsed_s=0.0, decision=decision, scs=scs, motion_s=1.0 if task else 0.0,
                           sensing_s=3.0 if task else 0.0, computation_s=0.0,
                           transmission_s=1.0 if decision == "offload" else 0.0, ready_at_s=t)


def run_mission(tmp_path, name, agent_script):
    port = free_port()
    cfg = load(overrides=["mission.robots=1", f"mission.name={name}", "mission.limited_detection_share=0",
                          "mission.time_limit_s=120"])
    keys = Keys(name)
    router = open_router(port)
    shaper = LinkShaper(router, keys, ChannelModel.from_config(cfg),
                        fixed_positions({"rc": (10.0, 10.0, 0.0), "uav/0": (50.0, 10.0, 20.0)}), publish_log=False)
    master = TimeMaster(router, keys, ["rc", "uav/0"], shaper=shaper)
    master.start()
    rc_session, agent_session = open_client(port), open_client(port)
    rc_clock = LockstepClock(rc_session, keys, "rc")
    station = RcStation(cfg, rc_clock, rc_session, tmp_path, detector=FixedDetector(0.9))
    result = {}

    def serve():
        # As the rc-station command does: leave the lockstep once the mission is over, so that time moves
        # on and the terminate reaches the robots.
        try:
            result["summary"] = station.run()
        finally:
            rc_clock.close()

    rc_thread = threading.Thread(target=serve, daemon=True)
    rc_thread.start()
    agent_clock = LockstepClock(agent_session, keys, "uav/0")
    try:
        agent_script(agent_clock, agent_session, keys, port)
    finally:
        # Like an agent at the end of its mission: leave the lockstep, so that time goes on for the RC.
        try:
            agent_clock.close()
        except Exception:  # the dying agent closed its session under its clock
            pass
    try:
        rc_thread.join(timeout=30)
        assert not rc_thread.is_alive(), "rc-station did not end the mission"
    finally:
        station.close()
        master.stop()
        master.close()
        shaper.close()
        for s in (rc_session, agent_session, router):
            s.close()
    return result["summary"], (tmp_path / "mission.jsonl").read_bytes()


def offloading_agent(clock, session, keys, port):
    pos = (50.0, 10.0, 20.0)
    jpeg = cv2.imencode(".jpg", np.zeros((9, 16, 3), np.uint8))[1].tobytes()
    clock.send("rc", "state", ready(0, 0, clock.now(), pos))
    for task in (1, 2):
        cmd = clock.wait_for(MotionCommand, 60).msg
        assert cmd.robot == 0 and cmd.timestep >= 1
        clock.sleep(2.0)                                   # fly and sense
        frames = tuple(Frame(jpeg=jpeg, sim_time_s=clock.now(), position_m=pos, attitude_deg=(0.0, 0.0, 0.0),
                             gimbal_deg=(30.0, 0.0), fire_share=0.01) for _ in range(3))
        clock.send("rc", "offload", OffloadBatch(robot=0, timestep=cmd.timestep, frames=frames,
                                                 charged_bytes=3 * 519_000, sent_at_s=clock.now()),
                   timestep=cmd.timestep)
        det = clock.wait_for(DetectionResult, 60).msg
        assert det.source == "rc" and det.scs == pytest.approx(0.9) and len(det.confidences) == 3
        clock.send("rc", "state", ready(0, task, clock.now(), pos, scs=det.scs, decision="offload"))
    end = clock.wait_for(MissionControl, 60).msg
    assert end.command == "terminate" and end.success


def test_mission_over_the_bus_succeeds_and_is_reproducible(tmp_path):
    summary, log1 = run_mission(tmp_path / "a", "bus1", offloading_agent)
    assert summary["success"] and summary["end_reason"] == "success" and summary["false_positive"] is False
    assert summary["robots"]["0"]["offloads"] == 2 and summary["mission_duration_s"] > 4.0
    _, log2 = run_mission(tmp_path / "b", "bus1", offloading_agent)
    assert log1 == log2
    assert (tmp_path / "a" / "summary.json").is_file()


def dying_agent(clock, session, keys, port):
    clock.send("rc", "state", ready(0, 0, clock.now(), (50.0, 10.0, 20.0)))
    clock.wait_for(MotionCommand, 60)
    session.close()  # the process dies: its presence token (held by its clock) goes, with no leave


def test_mission_ends_when_no_robot_is_left(tmp_path):
    summary, _ = run_mission(tmp_path, "bus2", dying_agent)
    assert summary["end_reason"] == "no_robots" and summary["robots"]["0"]["lost"]


CRASH_WORDS = ("crashed (the vehicle disarmed in flight): the vehicle disarmed in flight, 2.0 m from its goal "
               "(autopilot said: Crash detected: collision with an obstacle)")


def crashing_agent(clock, session, keys, port):
    from uav_agent.agent import Agent

    clock.send("rc", "state", ready(0, 0, clock.now(), (50.0, 10.0, 20.0)))
    clock.wait_for(MotionCommand, 60)
    clock.sleep(2.0)
    # What the agent does when its vehicle goes down: it tells the RC why over the radio, then goes.
    Agent.leave(type("Robot", (), {"clock": clock, "robot": 0})(), CRASH_WORDS)
    session.close()


def test_a_robot_that_says_why_it_leaves_is_lost_with_its_words(tmp_path):
    summary, log = run_mission(tmp_path / "a", "bus4", crashing_agent)
    assert summary["end_reason"] == "no_robots"
    assert summary["robots"]["0"]["lost"] and summary["robots"]["0"]["lost_because"] == CRASH_WORDS
    lost = [line for line in log.splitlines() if b'"robot_lost"' in line]
    assert len(lost) == 1 and b"Crash detected" in lost[0]
    # Heard over the shaped radio at a mission time, not when the token went: the same log again.
    _, log2 = run_mission(tmp_path / "b", "bus4", crashing_agent)
    assert log2 == log


def stopping_operator(clock, session, keys, port):
    clock.send("rc", "state", ready(0, 0, clock.now(), (50.0, 10.0, 20.0)))
    clock.wait_for(MotionCommand, 60)
    # d3arc run on Ctrl-C: a stop put straight on the control key, not through the radio.
    session.put(keys.control(), MissionControl(command="stop", mission=keys.mission, reason="operator").encode())
    end = clock.wait_for(MissionControl, 60).msg
    assert end.command == "terminate" and end.reason == "stopped" and not end.success


def test_operator_stop_ends_the_mission_with_its_log(tmp_path):
    summary, log = run_mission(tmp_path, "bus3", stopping_operator)
    assert summary["end_reason"] == "stopped" and b'"reason":"stopped"' in log
