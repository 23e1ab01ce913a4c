"""The RC's mission logic, message by message, without a bus."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from comms.messages import Cfa, ReadinessReport
from d3arc.config import load
from d3arc.metrics import fire_in_view, summarise, window_fire_share
from rc_station.core import RcCore
from rc_station.mission_log import MissionLog, encode


def report(robot, task, t, scs=0.0, pos=(200.0, 200.0, 40.0), in_cfa=False, decision="full", fire_share=None):
    return ReadinessReport(robot=robot, timestep=task, position_m=pos, yaw_deg=0.0, gimbal_tilt_deg=30.0,
                           cpu_freq_ratio=0.6, distance_to_rc_m=80.0, bandwidth_hz=20e6, rate_bps=60e6,
                           prev_scs=0.0, prev_elapsed_s=0.0, decision=decision if task else "", scs=scs,
                           motion_s=4.0 if task else 0.0, sensing_s=3.0 if task else 0.0,
                           computation_s=1.7 if task and decision != "offload" else 0.0,
                           transmission_s=2.0 if decision == "offload" else 0.0, ready_at_s=t, in_cfa=in_cfa,
                           fire_share_max=fire_share)


# No shipped networks or normaliser: these tests check the heuristic RC on raw rewards.
NO_MODELS = Path(__file__).resolve().parent / "no-models-here"


def core(*overrides, robots=2):
    cfg = load(overrides=["mission.strategy=ch-rbs", f"mission.robots={robots}", "mission.limited_detection_share=0.0",
                          *overrides])
    log = MissionLog(None)
    return RcCore(cfg, log, NO_MODELS), log


def of_type(log, kind):
    return [r for r in log.records if r["type"] == kind]


def test_timesteps_group_reports_within_tl_and_close_with_their_reward():
    rc, log = core()
    a = rc.on_report(report(0, 0, 10.0), 10.0)
    b = rc.on_report(report(1, 0, 10.15), 10.15)        # within 200 ms: same timestep
    assert a.commands[0].timestep == b.commands[0].timestep == 1
    c = rc.on_report(report(0, 1, 20.0, scs=0.3), 20.0)  # a new timestep; k = 1 closes
    assert c.commands[0].timestep == 2
    (ts,) = of_type(log, "timestep")
    assert ts["k"] == 1 and ts["ready"] == [0, 1] and ts["duration_s"] == pytest.approx(10.0)
    violations = sum(c["violation"] for c in of_type(log, "command") if c["k"] == 1)
    assert ts["eta_k"] == 0.0 and ts["reward"]["constr"] == pytest.approx(0.75 + violations)
    assert ts["reward"]["rr"] == pytest.approx(0.0 - 2 * (0.75 + violations) - 10.0 - 2 * ts["reward"]["ap"])
    assert ts["reward"]["rr_without_ap"] == pytest.approx(-2 * (0.75 + violations) - 10.0)
    cmd2 = of_type(log, "command")[-1]
    assert cmd2["rc_state"][6:] == [0.0, pytest.approx(10.0)]  # eta_{k-1}, T(k-1)


def test_commands_carry_the_cooperative_eta_prev_and_timestep_prev():
    rc, log = core()
    first = rc.on_report(report(0, 0, 10.0), 10.0).commands[0]
    assert (first.eta_prev, first.timestep_prev_s) == (0.0, 0.0)          # k = 1: no previous timestep
    rc.on_report(report(1, 0, 10.1), 10.1)
    rc.on_report(report(0, 1, 20.0, scs=0.3), 20.0)                       # k = 2 opens; k = 1 closes
    rc.on_report(report(1, 1, 20.1, scs=0.5), 20.1)
    cmd = rc.on_report(report(0, 2, 31.0, scs=0.1), 31.0).commands[0]    # k = 3 opens; k = 2 closes
    k2 = of_type(log, "timestep")[-1]
    # Robot 0's own last SCS (0.1) and task time are not what the robot state needs: the cooperative
    # eta_2 = max(0.3, 0.5) and T(2) = 31.0 - 20.0 are.
    assert k2["k"] == 2 and cmd.timestep == 3
    assert cmd.eta_prev == pytest.approx(0.5) and cmd.timestep_prev_s == pytest.approx(11.0)
    assert of_type(log, "command")[-1]["rc_state"][6:] == [cmd.eta_prev, cmd.timestep_prev_s]


def test_commands_stay_in_range_and_geofence_and_are_deterministic():
    def run():
        rc, log = core()
        outs = [rc.on_report(report(0, 0, 1.0, pos=(3.0, 527.0, 40.0)), 1.0),
                rc.on_report(report(1, 0, 1.1), 1.1)]
        return outs, log

    outs, log = run()
    edge = outs[0].commands[0]
    assert 0 <= edge.position_m[0] <= 23 and 507 <= edge.position_m[1] <= 530
    assert not edge.position_is_offset and 0 <= edge.gimbal_tilt_deg <= 90 and 0 <= edge.yaw_deg < 360
    mid = outs[1].commands[0]
    assert all(abs(p - q) <= 20 for p, q in zip(mid.position_m, (200, 200, 40)))
    _, log2 = run()
    assert [encode(r) for r in log.records] == [encode(r) for r in log2.records]


def test_ch_rbs_prefers_promising_regions():
    rc, log = core(robots=2)
    rc.on_report(report(0, 0, 0.0, pos=(90.0, 90.0, 40.0)), 0.0)
    rc.on_report(report(1, 0, 0.0, pos=(150.0, 90.0, 40.0)), 0.0)
    # Robot 1 saw something in its cube (120..180); robot 0, next door, gets sent towards it.
    rc.on_report(report(1, 1, 5.0, scs=0.4, pos=(150.0, 90.0, 40.0)), 5.0)
    out = rc.on_report(report(0, 1, 5.1, scs=0.0, pos=(115.0, 90.0, 40.0)), 5.1)
    assert out.commands[0].position_m[0] >= 120.0
    assert of_type(log, "command")[-1]["ap"] == pytest.approx(0.75 - 0.4)


def test_early_completion_hovers_then_completes():
    rc, log = core()
    rc.on_report(report(0, 0, 0.0), 0.0)
    out = rc.on_report(report(0, 1, 10.0, scs=0.8), 10.0)
    cmd = out.commands[0]
    assert cmd.position_m == (200.0, 200.0, 40.0) and cmd.yaw_deg == 0.0 and cmd.gimbal_tilt_deg == 30.0
    assert of_type(log, "command")[-1]["kind"] == "hover"
    out = rc.on_report(report(0, 2, 20.0, scs=0.9), 20.0)
    assert out.ended and not out.commands and rc.success
    end = of_type(log, "mission_end")[0]
    assert end["reason"] == "success" and end["completed_by"] == 0
    s = summarise(log.records)
    assert s["success"] and s["mission_duration_s"] == pytest.approx(20.0) and s["tufd_s"] == pytest.approx(10.0)
    assert s["mscs"] == pytest.approx(0.9) and s["false_positive"] is None
    assert s["movement_time_s"] == pytest.approx(8.0) and s["computation_time_s"] == pytest.approx(3.4)
    assert s["robots"]["0"]["onboard_full"] == 2 and not s["time_limit_reached"]
    assert rc.on_report(report(1, 0, 21.0), 21.0).commands == []  # nothing after the end


def test_random_strategy_ends_at_the_first_reliable_timestep():
    rc, log = core("mission.strategy=random")
    rc.on_report(report(0, 0, 0.0), 0.0)
    assert rc.on_report(report(0, 1, 10.0, scs=0.76), 10.0).ended


def test_cfa_relay_and_no_commands_to_robots_in_cfa():
    rc, log = core(robots=3)
    rc.on_report(report(0, 0, 0.0, pos=(100.0, 100.0, 40.0)), 0.0)
    rc.on_report(report(1, 0, 0.0, pos=(150.0, 100.0, 40.0)), 0.0)
    rc.on_report(report(2, 0, 0.0, pos=(400.0, 400.0, 40.0)), 0.0)
    cfa = Cfa(sender=0, timestep=1, position_m=(100.0, 100.0, 40.0), yaw_deg=90.0, confidence=0.6)
    out = rc.on_cfa(cfa, 9.0)
    assert [r for r, _ in out.relays] == [2]            # robot 1 is within 100 m: it heard the broadcast
    assert rc.on_cfa(cfa, 9.5).relays == []             # the same call twice is relayed once
    out = rc.on_report(report(1, 1, 10.0, scs=0.1, in_cfa=True), 10.0)
    assert out.commands == []
    out = rc.on_report(report(1, 2, 14.0, scs=0.1, in_cfa=False), 14.0)
    assert len(out.commands) == 1 and of_type(log, "cfa_exit")[0]["robot"] == 1


def test_a_relayed_call_is_joined_unless_the_travel_is_too_long():
    from d3arc.decision import CfaCall, should_join

    rc, _ = core(robots=3)
    rc.on_report(report(0, 0, 0.0, pos=(100.0, 100.0, 40.0)), 0.0)
    rc.on_report(report(1, 0, 0.0, pos=(250.0, 100.0, 40.0)), 0.0)     # 150 m from the caller
    rc.on_report(report(2, 0, 0.0, pos=(500.0, 100.0, 40.0)), 0.0)     # 400 m
    cfa = Cfa(sender=0, timestep=1, position_m=(100.0, 100.0, 40.0), yaw_deg=90.0, confidence=0.6)
    relays = rc.on_cfa(cfa, 9.0).relays
    assert [r for r, _ in relays] == [1, 2]              # both beyond delta_CFA: neither heard the broadcast
    cfg = rc.config
    speed = cfg.physical.speed_m_s * cfg.d3arc.cfa_factor
    call = CfaCall(cfa.sender, cfa.position_m, cfa.yaw_deg, cfa.confidence, cfa.timestep)
    joins = {r: should_join(r, (250.0 if r == 1 else 500.0, 100.0, 40.0), call, speed, cfg.d3arc.cfa_max_travel_s)
             for r, _ in relays}
    assert joins == {1: True, 2: False}                  # 15 s of travel at 10 m/s joins, 40 s does not


def test_cfa_is_inert_for_strategies_without_it():
    rc, _ = core("mission.strategy=h-rbs", robots=2)
    rc.on_report(report(0, 0, 0.0, pos=(100.0, 100.0, 40.0)), 0.0)
    rc.on_report(report(1, 0, 0.0, pos=(400.0, 400.0, 40.0)), 0.0)
    assert rc.on_cfa(Cfa(0, 1, (100.0, 100.0, 40.0), 0.0, 0.6), 1.0).relays == []
    assert len(rc.on_report(report(1, 1, 5.0, in_cfa=True), 5.0).commands) == 1


def test_time_limit_and_lost_robots_end_the_mission():
    rc, log = core("mission.time_limit_s=60")
    assert not rc.on_time(1000.0).ended                 # no mission before the first timestep
    rc.on_report(report(0, 0, 5.0), 5.0)
    assert rc.deadline() == 65.0 and not rc.on_time(64.9).ended
    assert rc.on_time(65.0).ended and summarise(log.records)["time_limit_reached"]
    rc, log = core()
    rc.on_report(report(0, 0, 5.0), 5.0)
    assert not rc.on_robot_lost(1, 6.0).ended
    assert rc.on_report(report(1, 0, 6.5), 6.5).commands == []  # a lost robot gets no commands
    assert rc.on_robot_lost(0, 7.0).ended and rc.end_reason == "no_robots"


def test_a_robot_lost_with_its_own_words_keeps_them_in_the_summary():
    rc, log = core()
    rc.on_report(report(0, 0, 5.0), 5.0)
    rc.on_report(report(1, 0, 5.0), 5.0)
    assert not rc.on_robot_lost(1, 6.0, "crashed (the vehicle disarmed in flight): Crash detected").ended
    assert not rc.on_robot_lost(1, 6.4).ended            # its token goes after it spoke: nothing new
    lost = [r for r in log.records if r["type"] == "robot_lost"]
    assert [(r["robot"], r["t"], r.get("reason")) for r in lost] == \
        [(1, 6.0, "crashed (the vehicle disarmed in flight): Crash detected")]
    assert rc.on_robot_lost(0, 7.0).ended                 # gone without a word
    robots = summarise(log.records)["robots"]
    assert robots["1"]["lost_because"] == "crashed (the vehicle disarmed in flight): Crash detected"
    assert robots["0"]["lost"] and "lost_because" not in robots["0"]


def test_remote_detection_is_capped_for_limited_robots_and_gives_ground_truth():
    cfg = load(overrides=["mission.robots=2", "mission.limited_detection_share=1.0"])
    for seed in range(50):
        cfg2 = load(overrides=["mission.robots=2", "mission.limited_detection_share=0.5", f"mission.seed={seed}"])
        rc = RcCore(cfg2, MissionLog(None))
        if rc.limited:
            break
    limited = rc.limited[0]
    out = rc.on_remote_detection(limited, 3, [0.9] * 33, 0.9, 12.0, fire_share=0.0)
    assert out.detections[0].scs == pytest.approx(cfg.mission.limited_detection_cap)
    other = 1 - limited
    assert rc.on_remote_detection(other, 3, [0.9] * 33, 0.9, 12.0).detections[0].scs == 0.9


def test_false_positive_from_offloaded_ground_truth():
    rc, log = core()
    rc.on_report(report(0, 0, 0.0), 0.0)
    for task, t in ((1, 10.0), (2, 20.0)):
        rc.on_remote_detection(0, task, [0.9] * 33, 0.9, t - 1, fire_share=0.0)
        rc.on_report(report(0, task, t, scs=0.9, decision="offload"), t)
    s = summarise(log.records)
    assert s["success"] and s["false_positive"] is True and s["tufd_s"] is None
    assert s["transmission_time_s"] == pytest.approx(4.0) and s["robots"]["0"]["offloads"] == 2


@pytest.mark.parametrize("deciding_share, false_positive", [(0.004, False), (0.0, True)])
def test_false_positive_of_an_onboard_window_from_the_reports_ground_truth(deciding_share, false_positive):
    rc, log = core()
    rc.on_report(report(0, 0, 0.0), 0.0)
    rc.on_report(report(0, 1, 10.0, scs=0.8, fire_share=0.02), 10.0)          # hover: the fire was in view
    rc.on_report(report(0, 2, 20.0, scs=0.9, fire_share=deciding_share), 20.0)  # completes, on board
    s = summarise(log.records)
    assert s["success"] and s["false_positive"] is false_positive
    assert of_type(log, "report")[-1]["fire_share_max"] == deciding_share
    assert s["tufd_s"] == pytest.approx(10.0)  # the first reliable window saw the fire either way


def test_onboard_window_without_the_fire_is_no_valid_first_detection():
    rc, log = core()
    rc.on_report(report(0, 0, 0.0), 0.0)
    rc.on_report(report(0, 1, 10.0, scs=0.8, fire_share=0.0), 10.0)
    rc.on_report(report(0, 2, 20.0, scs=0.9, fire_share=0.01), 20.0)
    s = summarise(log.records)
    assert s["false_positive"] is False and s["tufd_s"] == pytest.approx(20.0)


def test_one_rule_for_onboard_and_offloaded_windows():
    frames = [SimpleNamespace(fire_share=x) for x in (0.0, 0.003, 0.001)]
    assert window_fire_share(frames) == 0.003 and window_fire_share([]) is None
    assert (fire_in_view(0.003), fire_in_view(0.0), fire_in_view(None)) == (True, False, None)


def test_mission_log_lines_are_canonical(tmp_path):
    log = MissionLog(tmp_path / "m.jsonl")
    log({"type": "x", "b": np.float64(1.5), "a": np.int64(2), "inf": float("inf")})
    log.close()
    assert (tmp_path / "m.jsonl").read_text() == '{"a":2,"b":1.5,"inf":null,"type":"x"}\n'


def test_a_repeated_report_gets_the_same_command_and_counts_nothing():
    rc, log = core()
    first = rc.on_report(report(0, 0, 1.0), 1.0).commands[0]
    n = len(log.records)
    again = rc.on_report(report(0, 0, 3.0), 3.0).commands
    assert again == [first] and len(log.records) == n


def test_geofence_floor_is_half_the_take_off_altitude_below_the_first_ready_position():
    rc, log = core("mission.altitude_m=20")
    rc.on_report(report(0, 0, 1.0, pos=(200.0, 200.0, 52.0)), 1.0)
    for task in range(1, 15):
        cmd = rc.on_report(report(0, task, 10.0 * task, pos=(200.0, 200.0, 43.0)), 10.0 * task).commands[0]
        assert cmd.position_m[2] >= 42.0
    assert any(c["violation"] > 0 for c in of_type(log, "command"))


def test_warm_up_samples_pair_commands_with_the_reports_and_rewards_they_led_to():
    from d3arc.decision import Normaliser, mutual_reward
    from d3arc.decision.reward import RewardTerms
    from d3arc.decision.samples import from_records

    rc, log = core("mission.strategy=random")
    rc.on_report(report(0, 0, 0.0), 0.0)
    rc.on_report(report(1, 0, 0.1), 0.1)
    rc.on_report(report(0, 1, 10.0, scs=0.3, decision="offload"), 10.0)
    rc.on_report(report(1, 1, 12.0, scs=0.1, decision="quantized"), 12.0)
    rc.on_report(report(0, 2, 20.0, scs=0.2, decision="full"), 20.0)
    rc.end(25.0, "stopped")
    s = from_records(log.records)
    assert len(s) == 3 and s.rc.shape == (3, 13) and s.robot.shape == (3, 11)
    assert s.robot[:, 8:].tolist() == [[1, 0, 0], [0, 0, 1], [0, 1, 0]]
    first_cmd = of_type(log, "command")[0]
    assert s.rc[0].tolist() == first_cmd["rc_state"] + first_cmd["action"]
    k2 = of_type(log, "timestep")[1]                   # the timestep robot 0's first outcome opened
    # The chain's terms: the confidence its report found, the command's own violation, AP and duration.
    eta_min = rc.d.eta_min
    assert s.terms[0].tolist() == [k2["reward"]["eta"], max(0.0, eta_min - k2["reward"]["eta"]) +
                                   first_cmd["violation"], 10.0 - first_cmd["t"], first_cmd["ap"]]
    assert s.terms[0][0] == 0.3 and s.terms[1][2] == 12.0 - 0.1
    norm = Normaliser.fit(s.terms)
    assert np.isfinite(mutual_reward(norm.transform(RewardTerms(*s.terms[0])), [1, 2, 1, 2]))


def test_remote_detection_of_a_window_with_unreadable_frames():
    import cv2

    from comms.messages import Frame, OffloadBatch
    from rc_station.core import remote_scs
    from rc_station.station import decode_frames

    good = cv2.imencode(".jpg", np.full((9, 16, 3), 200, np.uint8))[1].tobytes()
    frames = tuple(Frame(jpeg=j, sim_time_s=0.0, position_m=(0.0, 0.0, 0.0), attitude_deg=(0.0, 0.0, 0.0),
                         gimbal_deg=(0.0, 0.0), fire_share=f) for j, f in ((good, 0.2), (b"not a jpeg", 0.0)))
    images, share = decode_frames(OffloadBatch(robot=0, timestep=1, frames=frames))
    assert len(images) == 1 and images[0].shape == (9, 16, 3) and share == 0.2

    class Half:
        def predict(self, batch):
            return np.full(len(batch), 0.5)

    assert remote_scs(Half(), images) == ([0.5], 0.5)
    assert remote_scs(Half(), []) == ([], 0.0)


def test_time_limit_ends_at_the_deadline_whatever_the_rounding():
    # (start + 60) - start is 59.99999999999999 in floats for this start: the limit must still fire at the
    # deadline, or the RC waits for a time it already has and the lockstep clock freezes.
    start = 11.438111063522632
    rc, _ = core("mission.time_limit_s=60")
    rc.on_report(report(0, 0, start), start)
    assert rc.deadline() - start < 60.0
    assert rc.on_time(rc.deadline()).ended
