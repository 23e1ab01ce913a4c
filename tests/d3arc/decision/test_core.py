"""The decision core against the paper's formulas and tables, by hand-computed values."""

import math

import numpy as np
import pytest

from d3arc.config import load
from d3arc.decision import (ROBOT_ACTIONS, ActionRanges, Bounds, Category, EarlyCompletion, Normaliser,
                            RcState, RegionHistory, RewardTerms, RobotAction, RobotState, computation_time_s,
                            constraint_penalty, cooperative_confidence, draw_resources, frames_per_window,
                            hover_candidate, limited_detection_robots, link_rate_bps, movement_time_s, mutual_reward,
                            rc_features, robot_action_matrix, robot_features, sample_candidates, stream,
                            transmission_time_s, window_computation_time_s, window_transmission_time_s)

CFG = load()


def test_state_vectors_have_the_papers_eight_values_and_encodings_their_widths():
    rs = RobotState(10, 45, 0.5, 100, 20e6, 50e6, 0.3, 4.0)
    assert rs.vector().tolist() == [10, 45, 0.5, 100, 20e6, 50e6, 0.3, 4.0]
    assert robot_features(rs, robot_action_matrix()).shape == (3, 11)
    assert robot_action_matrix().tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    rc = RcState(1, 2, 3, 90, 30, 50, 0.1, 2.0)
    f = rc_features(rc, np.ones((7, 5)))
    assert f.shape == (7, 13) and f[0, :8].tolist() == [1, 2, 3, 90, 30, 50, 0.1, 2.0]
    with pytest.raises(ValueError):
        RobotAction(True, "full")
    with pytest.raises(ValueError):
        RobotAction(False, None)
    assert [a.label for a in ROBOT_ACTIONS] == ["offload", "full", "quantized"]


def test_time_model_matches_hand_computation():
    assert frames_per_window(11, 3) == 33
    # 33 frames x 20.23 GFLOP / (8 FLOP/cycle x 6 cores x 2 GHz)
    assert computation_time_s(33, 20.23, 8, 6, 2e9) == pytest.approx(33 * 20.23e9 / 96e9)
    assert window_computation_time_s(CFG, "quantized", 3.2e9) == pytest.approx(33 * 5.05e9 / (48 * 3.2e9))
    # 33 x 519 KB at 100 Mbit/s
    assert transmission_time_s(33, 519_000, 100e6) == pytest.approx(33 * 519_000 * 8 / 100e6)
    assert window_transmission_time_s(CFG, 100e6, in_cfa=True) == pytest.approx(16 * 519_000 * 8 / 100e6)
    assert transmission_time_s(33, 1, 0.0) == math.inf
    assert movement_time_s(3, 4, -2, 5, 2) == pytest.approx(1.0 + 1.0)
    assert movement_time_s(3, 4, 0, 5, 2, hover_s=0.5, speed_factor=2) == pytest.approx(0.5 + 0.5)


def test_resource_draws_are_seeded_per_robot_and_timestep_and_in_range():
    a = draw_resources(CFG, 1, 7)
    # Draw others first: the order of draws must not matter.
    for r in range(3):
        for k in range(9):
            draw_resources(CFG, r, k)
    assert draw_resources(CFG, 1, 7) == a
    assert draw_resources(CFG, 1, 8) != a and draw_resources(CFG, 2, 7) != a
    draws = [draw_resources(CFG, r, k) for r in range(4) for k in range(200)]
    f = np.array([d.cpu_freq_hz for d in draws])
    b = np.array([d.bandwidth_hz for d in draws])
    s = np.array([d.shadowing_db for d in draws])
    assert f.min() >= 1.5e9 and f.max() <= 3.2e9 and b.min() >= 15e6 and b.max() <= 30e6
    assert abs(s.std() - 8.0) < 0.8
    fixed = load(overrides=["network.bandwidth_fixed_hz=20e6"])
    assert draw_resources(fixed, 1, 7).bandwidth_hz == 20e6
    assert draw_resources(fixed, 1, 7).cpu_freq_hz == a.cpu_freq_hz  # other streams untouched
    # The channel the robot sees is the one the link shaper charges.
    from d3arc.channel import ChannelModel
    ch = ChannelModel.from_config(CFG).draw(1, 7)
    assert (a.bandwidth_hz, a.shadowing_db) == (ch.bandwidth_hz, ch.shadowing_db)
    assert link_rate_bps(CFG, 60.0, a) == ChannelModel.from_config(CFG).budget(60.0, ch.bandwidth_hz,
                                                                              ch.shadowing_db).rate_bps
    other = load(overrides=["mission.seed=2"])
    assert draw_resources(other, 1, 7) != a


def test_limited_detection_subset_is_at_most_half_and_seeded():
    for seed in range(20):
        cfg = load(overrides=[f"mission.seed={seed}", "mission.robots=4"])
        ids = limited_detection_robots(cfg)
        assert len(ids) <= 2 and all(0 <= i < 4 for i in ids)
        assert ids == limited_detection_robots(cfg)
    assert stream(1, "x", 0, 0).random() == stream(1, "x", 0, 0).random()


def test_reward_terms_and_normaliser():
    assert cooperative_confidence([0.2, 0.6, 0.1]) == 0.6 and cooperative_confidence([]) == 0.0
    assert constraint_penalty(0.5, 0.75, [1.0, 0.5]) == pytest.approx(0.25 + 1.5)
    t = RewardTerms(eta=0.5, constr=0.25, time=10.0, ap=1.0)
    assert mutual_reward(t, [1, 2, 1, 2]) == pytest.approx(0.5 - 0.5 - 10 - 2)
    assert mutual_reward(t, [1, 2, 1, 2], use_ap=False) == pytest.approx(0.5 - 0.5 - 10)
    samples = [RewardTerms(0.0, 0.75, 4.0, 1.0), RewardTerms(0.5, 0.25, 8.0, 1.0), RewardTerms(1.0, 0.0, 12.0, 1.0)]
    n = Normaliser.fit(samples)
    # min-max: eta -> 0, .5, 1 (mean .5); then / mean -> 0, 1, 2
    assert n.scale("eta", 0.5) == pytest.approx(1.0) and n.scale("time", 12.0) == pytest.approx(2.0)
    assert n.scale("ap", 5.0) == 0.0  # constant during warm-up
    scaled = n.transform(RewardTerms(1.0, 0.0, 4.0, 1.0))
    assert (scaled.eta, scaled.constr, scaled.time) == pytest.approx((2.0, 0.0, 0.0))


def test_normaliser_round_trip(tmp_path):
    n = Normaliser.fit(np.array([[0.0, 1.0, 2.0, 3.0], [1.0, 2.0, 5.0, 4.0]]))
    n.save(tmp_path / "n.json")
    assert Normaliser.load(tmp_path / "n.json") == n
    with pytest.raises(FileNotFoundError, match="missing.json"):
        Normaliser.load(tmp_path / "missing.json")


def test_region_history_categories_and_penalty():
    h = RegionHistory(60.0)
    assert h.region_of((59.9, 60.0, 0)) == (0, 1, 0)
    r = (0, 0, 0)
    assert h.category(r) is Category.UNEXPLORED and h.penalty(r, 0.75, 1.5) == 1.0
    h.visit((10, 10, 20), 0.0)
    h.visit((20, 10, 20), 0.0)
    assert h.category(r) is Category.UNINFORMATIVE and h.penalty(r, 0.75, 1.5) == pytest.approx(3.0)
    h.visit((30, 30, 30), 0.5)
    assert h.category(r) is Category.PROMISING and h.penalty(r, 0.75, 1.5) == pytest.approx(0.25)
    h.visit((30, 30, 30), 0.9)
    assert h.penalty(r, 0.75, 1.5) == 0.0
    ap = h.penalties(np.array([[1, 1, 1], [70, 1, 1]]), 0.75, 1.0)
    assert ap.tolist() == [0.0, 1.0]


def test_candidates_uniform_within_ranges_and_clipped_to_bounds():
    rng = np.random.default_rng(0)
    bounds = Bounds.world(CFG)
    ranges = ActionRanges.from_config(CFG)
    c = sample_candidates(rng, 1000, (265, 265, 40), 0.0, 45.0, ranges, bounds)
    a = c.actions
    assert a.shape == (1000, 5) and np.all(np.abs(a[:, :3]) <= 20) and np.all(np.abs(a[:, 3]) <= 90)
    assert np.all((a[:, 4] >= 0) & (a[:, 4] <= 90)) and np.all(c.violation == 0)
    assert a[:, 0].min() < -18 and a[:, 0].max() > 18  # spans the range
    assert np.all((c.headings_deg >= 0) & (c.headings_deg < 360))
    edge = sample_candidates(rng, 1000, (5, 525, 40), 0.0, 45.0, ranges, bounds)
    assert np.all(edge.targets[:, 0] >= 0) and np.all(edge.targets[:, 1] <= 530)
    requested_out = edge.violation > 0
    assert requested_out.any() and np.allclose(edge.targets, bounds.clip(edge.targets))
    h = hover_candidate((5, 5, 40), 350.0, 30.0, bounds)
    assert h.actions.tolist() == [[0, 0, 0, 0, 30]] and h.headings_deg.tolist() == [350.0]


def test_narrowed_tilt_range_shrinks_around_the_current_tilt():
    r = ActionRanges.from_config(CFG).scaled((0.5, 0.5, 0.5))
    assert r.axis_m == 10 and r.yaw_deg == 45
    assert r.tilt_interval(30.0) == pytest.approx((15.0, 60.0))
    assert ActionRanges.from_config(CFG).scaled((2, 3, 2)).tilt_interval(30.0) == (0.0, 90.0)
    assert ActionRanges.from_config(CFG).scaled((2, 3, 2)).yaw_deg == 180.0


def test_early_completion_follows_the_listing():
    e = EarlyCompletion(0.75, 0.2, esp=2, c_thr=2, fv=[0.03, 0.1, 0.1])
    s = e.step(0.1)
    assert (s.hover, s.complete, s.branch, s.scale) == (False, False, "reset", (1, 1, 1))
    s = e.step(0.3)  # c_low = 1 < c_thr: decrease
    assert s.branch == "intermediate-decrease" and s.scale == pytest.approx((0.97, 0.9, 0.9))
    s = e.step(0.4)  # c_low = 2: increase from the decreased ranges
    assert s.branch == "intermediate-increase" and s.scale == pytest.approx((0.97 * 1.03, 0.9 * 1.1, 0.9 * 1.1))
    s = e.step(0.8)  # reliable: hover, c_stop = 1, ranges kept
    assert s.hover and not s.complete and e.c_low == 0
    s = e.step(0.5)  # intermediate again resets c_stop
    assert not s.hover and e.c_stop == 0 and e.c_low == 1
    assert e.step(0.8).hover and e.step(0.9).complete  # two consecutive reliable timesteps
    assert e.step(0.0).scale == (1, 1, 1) and (e.c_stop, e.c_low) == (0, 0)
