"""CFA rules and the strategies' policies, including the refusal to start without trained networks."""

import numpy as np
import pytest

from d3arc.config import load
from d3arc.decision import (ROBOT_ACTIONS, ActionRanges, Bounds, CfaCall, CfaTracker, MissingNetworkError,
                            RcContext, RcState, RobotState, cfa_move, cfa_terms, choose_detection,
                            detection_times, draw_resources, mechanisms, rc_policy, reached, robot_policy,
                            robot_state, sample_candidates, should_call_for_aid, should_join)
from d3arc.decision import rfnn

CFG = load()
CALL = CfaCall(sender=0, position_m=(100.0, 100.0, 40.0), yaw_deg=90.0, confidence=0.6, timestep=3)


def test_cfa_trigger_is_best_so_far_between_eta_cfa_and_eta_min():
    assert should_call_for_aid(0.6, None, 0.5, 0.75)
    assert not should_call_for_aid(0.6, 0.6, 0.5, 0.75)   # equal to the best: no new call
    assert not should_call_for_aid(0.45, None, 0.5, 0.75)
    assert not should_call_for_aid(0.8, None, 0.5, 0.75)  # reliable: early completion, not CFA
    t = CfaTracker(CFG)
    assert [t.observe(x) for x in (0.3, 0.55, 0.52, 0.6, 0.9, 0.7)] == [False, True, False, True, False, False]


def test_cfa_join_within_travel_time_not_sender_and_better_calls_replace():
    # The CFA speed of the defaults: 5 m/s cruise x fv_CFA 2; 30 s of travel reach 300 m.
    speed, most = CFG.physical.speed_m_s * CFG.d3arc.cfa_factor, CFG.d3arc.cfa_max_travel_s
    assert (speed, most) == (10.0, 30.0)
    assert should_join(1, (150, 100, 40), CALL, speed, most)
    assert should_join(1, (250, 100, 40), CALL, speed, most)       # beyond delta_CFA: reached by the relay
    assert not should_join(1, (500, 100, 40), CALL, speed, most)   # 400 m: 40 s of travel, too far
    assert not should_join(0, (100, 100, 40), CALL, speed, most)
    weaker = CfaCall(2, (120, 100, 40), 0.0, 0.55, 4)
    assert not should_join(1, (150, 100, 40), weaker, speed, most, current=CALL)
    stronger = CfaCall(2, (120, 100, 40), 0.0, 0.7, 4)
    assert should_join(1, (150, 100, 40), stronger, speed, most, current=CALL)


def test_cfa_terms_normalised_and_best_candidate_heads_for_the_report():
    pos = np.array([160.0, 100.0, 40.0])
    c = sample_candidates(np.random.default_rng(1), 1000, pos, 270.0, 45.0, ActionRanges.from_config(CFG),
                          Bounds.world(CFG))
    terms = cfa_terms(c, pos, CALL)
    assert terms.shape == (1000, 3)
    assert np.all((terms[:, 1] >= 0) & (terms[:, 1] <= 1)) and np.all((terms[:, 2] >= 0) & (terms[:, 2] <= 1))
    best = np.argmin(terms.sum(axis=1))
    assert c.actions[best, 0] < -10  # moves west, towards x = 100
    assert terms[best, 0] < 0.9
    i, cands = cfa_move(CFG, 1, 0, pos, 270.0, 45.0, CALL, Bounds.world(CFG))
    assert cands.actions[i, 0] < -10 and cfa_move(CFG, 1, 0, pos, 270.0, 45.0, CALL, Bounds.world(CFG))[0] == i


def test_reached_is_same_cube_or_within_half_a_cube():
    assert reached((100, 100, 40), CALL, 60.0)
    assert reached((125, 100, 40), CALL, 60.0)      # 25 m away, across a cube face
    assert reached((119, 119, 59), CALL, 60.0)      # same cube (60..120)
    assert not reached((170, 100, 40), CALL, 60.0)


def test_threshold_offload_rule():
    policy = robot_policy("h-rbs", CFG)
    rng = np.random.default_rng(0)

    def decide(rate, fr):
        return choose_detection(policy, RobotState(0, 0, fr, 50, 20e6, rate, 0, 0), rng)

    assert decide(110e6, 0.5).offload                      # only transmission clears 0.85
    assert not decide(50e6, 0.9).offload                   # only processing clears 0.65
    assert decide(90e6, 0.2).offload                       # neither: transmission gap 0.1 < 0.45
    assert not decide(10e6, 0.6).offload                   # neither: processing gap 0.05 smaller
    both = {decide(115e6, 0.9).label for _ in range(60)}
    assert both == {"offload", "full", "quantized"}        # random offload choice, random onboard model


def test_rc_policies_of_the_heuristics():
    state = RcState(100, 100, 40, 0, 45, 80, 0.1, 3)
    c = sample_candidates(np.random.default_rng(2), 50, state.position, 0.0, 45.0, ActionRanges.from_config(CFG),
                          Bounds.world(CFG))
    ap = np.ones(50)
    ap[[7, 9]] = 0.2
    picks = {rc_policy("ch-rbs", CFG).choose(state, c, RcContext(np.random.default_rng(s), ap)) for s in range(30)}
    assert picks == {7, 9}
    picks = {rc_policy("h-rbs", CFG).choose(state, c, RcContext(np.random.default_rng(s))) for s in range(30)}
    assert len(picks) > 10
    assert mechanisms("d3ar").cfa is False and mechanisms("d3ar").coverage is False
    assert mechanisms("ch-rbs").cfa and mechanisms("h-rbs").early_completion and not mechanisms("random").cfa


def test_learning_strategies_refuse_to_start_without_networks(tmp_path):
    for strategy in ("d3arc", "d3ar"):
        with pytest.raises(MissingNetworkError, match="rfnn-rc.pt"):
            rc_policy(strategy, CFG, tmp_path)
        with pytest.raises(MissingNetworkError, match="rfnn-robot.pt"):
            robot_policy(strategy, CFG, tmp_path)


def test_forward_looking_policies_use_saved_networks(tmp_path):
    torch = pytest.importorskip("torch")
    robot = rfnn.build_for(CFG, "robot")
    assert [m.out_features for m in robot.net if isinstance(m, torch.nn.Linear)] == [128, 64, 32, 1]
    rc = rfnn.build_for(CFG, "rc")
    assert [m.out_features for m in rc.net if isinstance(m, torch.nn.Linear)] == [128, 64, 64, 32, 1]
    with torch.no_grad():  # an RFNN that prefers offloading and large dx
        for m in robot.net:
            if isinstance(m, torch.nn.Linear):
                m.weight.zero_(); m.bias.zero_()
        robot.net[-1].bias.fill_(0.0)
        robot.net[0].weight[0, 8] = 1.0
        robot.net[3].weight[0, 0] = 1.0
        robot.net[6].weight[0, 0] = 1.0
        robot.net[9].weight[0, 0] = 1.0
    rfnn.save(robot, tmp_path / "rfnn-robot.pt", "robot")
    rfnn.save(rc, tmp_path / "rfnn-rc.pt", "rc")
    policy = robot_policy("d3ar", CFG, tmp_path)
    s = RobotState(0, 0, 0.5, 50, 20e6, 50e6, 0, 0)
    assert choose_detection(policy, s, np.random.default_rng(0)).offload
    state = RcState(100, 100, 40, 0, 45, 80, 0.1, 3)
    c = sample_candidates(np.random.default_rng(2), 20, state.position, 0.0, 45.0, ActionRanges.from_config(CFG),
                          Bounds.world(CFG))
    assert 0 <= rc_policy("d3ar", CFG, tmp_path).choose(state, c, RcContext(np.random.default_rng(0))) < 20
    with pytest.raises(FileNotFoundError, match="reward-normaliser.json"):
        rc_policy("d3arc", CFG, tmp_path)
    with pytest.raises(ValueError, match="'robot' RFNN"):
        rfnn.load(tmp_path / "rfnn-robot.pt", "rc")


def test_robot_side_helpers():
    res = draw_resources(CFG, 0, 1)
    st = robot_state(CFG, res, 10, 20, 30, 40e6, 0.1, 2.0)
    assert st.cpu_freq_ratio == pytest.approx(res.cpu_freq_hz / 3.2e9) and st.bandwidth_hz == res.bandwidth_hz
    comp, tx = detection_times(CFG, ROBOT_ACTIONS[0], res, 40e6)
    assert comp == 0 and tx == pytest.approx(33 * 519_000 * 8 / 40e6)
    comp, tx = detection_times(CFG, ROBOT_ACTIONS[1], res, 40e6)
    assert tx == 0 and comp == pytest.approx(33 * 20.23e9 / (48 * res.cpu_freq_hz))
