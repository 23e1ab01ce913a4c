"""Look-forward accuracy: the RC logs both networks' estimates, and the summary pairs them with the
rewards observed as the warm-up samples pair commands, reports and rewards."""

import dataclasses
import json

import numpy as np
import pytest

from d3arc.config import load
from d3arc.decision import Normaliser, mutual_reward
from d3arc.decision.reward import RewardTerms
from d3arc.decision.policies import ForwardLookingRc
from d3arc.decision.rfnn import LOOK_FORWARD_FILE, NORMALISER_FILE
from d3arc.metrics import load_mae_max, summarise
from rc_station.core import RcCore
from rc_station.mission_log import MissionLog

from .test_core import of_type, report

MAE_MAX = {"rc": 2.0, "robot": 1.0}
# Statistics under which a chain's reward without AP is 4 * eta - time_s (eta_min 0, no violations).
NORMALISER = {"minimum": {"eta": 0.0, "constr": 0.0, "time": 0.0, "ap": 0.0},
              "maximum": {"eta": 0.25, "constr": 1.0, "time": 1.0, "ap": 1.0},
              "mean_scaled": {"eta": 1.0, "constr": 1.0, "time": 1.0, "ap": 1.0}}


def start(strategy="d3arc", robots=3, mae_max=MAE_MAX, normalised=True):
    return {"type": "mission_start", "t": 0.0, "strategy": strategy, "robots": robots, "lfa_mae_max": mae_max,
            "eta_min": 0.0, "reward_mu": [1.0, 2.0, 1.0, 2.0], "reward_normaliser": NORMALISER if normalised else None}


def command(robot, k, estimate, t=None):
    return {"type": "command", "t": float(k if t is None else t), "k": k, "robot": robot, "kind": "move",
            "estimate": estimate, "violation": 0.0, "ap": 0.0}


def rep(robot, k, task_k, estimate, decision="full", t=None):
    return {"type": "report", "t": float(k if t is None else t), "k": k, "robot": robot, "task_k": task_k,
            "scs": 0.1, "decision": decision if task_k else "", "motion_s": 0.0, "sensing_s": 0.0,
            "computation_s": 0.0, "transmission_s": 0.0, "estimate": estimate}


def timestep(k, eta):
    return {"type": "timestep", "k": k, "t_start": float(k), "t_end": k + 1.0, "eta_k": eta,
            "reward": {"eta": eta, "rr": 0.0, "rr_without_ap": 0.0, "normalised": True}}


def mission(mae_max=MAE_MAX, normalised=True, strategy="d3arc"):
    """Robots 0 and 1 have two chains each; robot 2's only command is never followed by a report.
    A chain's observed reward is 4 * eta of its report's timestep minus its duration."""
    return [
        start(strategy, mae_max=mae_max, normalised=normalised),
        rep(0, 1, 0, None), command(0, 1, 1.5),
        rep(1, 1, 0, None), command(1, 1, 0.5),
        rep(2, 1, 0, None), command(2, 1, 9.0),          # never answered: no pair
        timestep(1, 0.0),
        rep(0, 2, 1, 0.5), command(0, 2, 0.0),           # 4 * 0.5 - 1 s = 1.0: RC 1.5, robot 0.5
        rep(1, 2, 1, 0.75, "offload"),                   # 1.0 again: RC 0.5, robot 0.75
        command(1, 2, -1.5),
        timestep(2, 0.5),
        rep(0, 3, 2, 0.25, "quantized", t=4.0),          # 4 * 0 - 2 s = -2.0: RC 0.0, robot 0.25
        command(0, 3, 9.0, t=4.0),                       # never answered
        rep(1, 3, 0, 7.0, t=4.0),                        # task_k 0: not the outcome of robot 1's command
        rep(1, 3, 2, -1.75, t=4.0),                      # -2.0: RC -1.5, robot -1.75
        timestep(3, 0.0),
        {"type": "mission_end", "t": 4.0, "reason": "time_limit", "success": False, "completed_by": None,
         "t_first": 1.0, "robots": {}},
    ]


def test_summary_gives_each_robots_maes_lfa_and_the_mlfa():
    s = summarise(mission())
    r0, r1, r2 = (s["robots"][str(r)] for r in range(3))
    # Robot 0: RC errors 0.5, 2.0 -> 1.25 (LFA 37.5); robot errors 0.5, 2.25 -> 1.375 (above MAE^max: 0).
    assert r0["lfa_pairs"] == 2 and r0["lfa_rc_mae"] == pytest.approx(1.25)
    assert r0["lfa_robot_mae"] == pytest.approx(1.375) and r0["lfa"] == pytest.approx(18.75)
    # Robot 1: RC errors 0.5, 0.5 (75); robot errors 0.25, 0.25 (75).
    assert r1["lfa_pairs"] == 2 and r1["lfa_rc_mae"] == pytest.approx(0.5)
    assert r1["lfa_robot_mae"] == pytest.approx(0.25) and r1["lfa"] == pytest.approx(75.0)
    assert r2 == {**r2, "lfa_pairs": 0, "lfa_rc_mae": None, "lfa_robot_mae": None, "lfa": None}
    assert s["mlfa"] == pytest.approx((18.75 + 75.0) / 2)   # robot 2 has no pair and does not count
    assert s["lfa_mae_max"] == MAE_MAX and s["lfa_unavailable"] is None
    json.dumps(s, allow_nan=False)


def test_without_a_reference_the_maes_stand_alone_and_the_summary_says_why():
    s = summarise(mission(mae_max=None))
    assert s["robots"]["0"]["lfa_rc_mae"] == pytest.approx(1.25) and s["robots"]["1"]["lfa_pairs"] == 2
    assert s["robots"]["0"]["lfa"] is None and s["mlfa"] is None
    assert "look-forward.json" in s["lfa_unavailable"]


def test_strategies_without_networks_have_no_lfa():
    records = [dict(r, estimate=None) if r["type"] in ("command", "report") else r
               for r in mission(strategy="ch-rbs", mae_max=None)]
    s = summarise(records)
    assert s["mlfa"] is None and "no network estimates" in s["lfa_unavailable"]
    assert all(v["lfa_pairs"] == 0 and v["lfa_rc_mae"] is None for v in s["robots"].values())


def test_rewards_on_another_scale_than_the_networks_are_not_compared():
    s = summarise(mission(normalised=False))
    assert s["mlfa"] is None and s["robots"]["0"]["lfa_pairs"] == 0 and "normalised" in s["lfa_unavailable"]


def test_a_summary_of_an_older_log_has_no_lfa():
    records = [{k: v for k, v in r.items() if k not in ("estimate", "lfa_mae_max")} for r in mission()]
    s = summarise(records)
    assert s["mlfa"] is None and s["lfa_mae_max"] is None and s["lfa_unavailable"]


def test_mae_max_is_read_from_look_forward_json(tmp_path):
    path = tmp_path / LOOK_FORWARD_FILE
    assert load_mae_max(path) is None                     # absent: no LFA, no error
    path.write_text(json.dumps({"mae_max": {"rc": 0.5, "robot": 0.25}, "missions": {"rc": 12, "robot": 12}}))
    assert load_mae_max(path) == {"rc": 0.5, "robot": 0.25}
    for bad in ("{", json.dumps({"mae_max": {"rc": 0.5}}), json.dumps({"mae_max": {"rc": 0.0, "robot": 1.0}}),
                json.dumps({"mae_max": [1, 2]})):
        path.write_text(bad)
        with pytest.raises(ValueError):
            load_mae_max(path)


# ------------------------------------------------------------------------------ the RC's records

def rc_estimate(features):
    """A stand-in RC network: 0.01 per metre of dx, -0.5 at dx = 0 (a hover)."""
    return 0.01 * np.asarray(features)[:, 8] - 0.5


def models(tmp_path, mae_max=MAE_MAX):
    Normaliser.fit(np.array([[0.0, 0.0, 1.0, 0.0], [1.0, 2.0, 30.0, 3.0]])).save(tmp_path / NORMALISER_FILE)
    if mae_max is not None:
        (tmp_path / LOOK_FORWARD_FILE).write_text(json.dumps({"mae_max": mae_max}))
    return tmp_path


def d3ar_core(models_dir):
    cfg = load(overrides=["mission.robots=2", "mission.limited_detection_share=0.0", "mission.strategy=d3ar"])
    log = MissionLog(None)
    return RcCore(cfg, log, models_dir, policy=ForwardLookingRc(rc_estimate)), log


def test_the_rc_logs_both_networks_estimates_and_the_reference(tmp_path):
    rc, log = d3ar_core(models(tmp_path))
    assert of_type(log, "mission_start")[0]["lfa_mae_max"] == MAE_MAX
    rc.on_report(report(0, 0, 0.0), 0.0)
    rc.on_report(report(1, 0, 0.1), 0.1)
    rc.on_report(dataclasses.replace(report(0, 1, 10.0, scs=0.3), estimate=-0.75), 10.0)
    rc.on_report(dataclasses.replace(report(1, 1, 12.0, scs=0.8), estimate=0.125), 12.0)   # hovers next
    rc.end(20.0, "stopped")
    reports, commands = of_type(log, "report"), of_type(log, "command")
    assert [r["estimate"] for r in reports] == [None, None, -0.75, 0.125]
    moves = [c for c in commands if c["kind"] == "move"]
    assert len(moves) == 3 and all(c["estimate"] == pytest.approx(0.01 * c["action"][0] - 0.5) for c in moves)
    (hover,) = [c for c in commands if c["kind"] == "hover"]
    assert hover["robot"] == 1 and hover["estimate"] == pytest.approx(-0.5)
    s = summarise(log.records)
    normaliser = Normaliser.load(tmp_path / NORMALISER_FILE)
    eta = {t["k"]: t["reward"]["eta"] for t in of_type(log, "timestep")}
    for robot, estimate in ((0, -0.75), (1, 0.125)):
        first, outcome = commands[robot], reports[2 + robot]      # each robot's command after take-off
        terms = RewardTerms(eta[outcome["k"]], max(0.0, rc.d.eta_min - eta[outcome["k"]]) + first["violation"],
                            outcome["t"] - first["t"], first["ap"])
        observed = mutual_reward(terms, rc.d.reward_mu, normaliser, use_ap=False)
        got = s["robots"][str(robot)]
        assert got["lfa_pairs"] == 1 and got["lfa_rc_mae"] == pytest.approx(abs(first["estimate"] - observed))
        assert got["lfa_robot_mae"] == pytest.approx(abs(estimate - observed))
    assert s["mlfa"] is not None and s["lfa_unavailable"] is None


def test_without_look_forward_json_the_rc_starts_and_logs_no_reference(tmp_path, caplog):
    rc, log = d3ar_core(models(tmp_path, mae_max=None))
    assert of_type(log, "mission_start")[0]["lfa_mae_max"] is None
    (tmp_path / LOOK_FORWARD_FILE).write_text("not json")
    rc, log = d3ar_core(tmp_path)
    assert of_type(log, "mission_start")[0]["lfa_mae_max"] is None and "look-forward" in caplog.text
    rc.on_report(report(0, 0, 0.0), 0.0)
    assert of_type(log, "command")[0]["estimate"] is not None


def test_heuristic_strategies_log_no_estimates(tmp_path):
    cfg = load(overrides=["mission.robots=1", "mission.limited_detection_share=0.0", "mission.strategy=ch-rbs"])
    log = MissionLog(None)
    rc = RcCore(cfg, log, models(tmp_path))
    rc.on_report(report(0, 0, 0.0), 0.0)
    rc.on_report(report(0, 1, 10.0, scs=0.8), 10.0)          # a move, then a hover
    assert [c["estimate"] for c in of_type(log, "command")] == [None, None]
    assert of_type(log, "mission_start")[0]["lfa_mae_max"] is None    # no networks, no reference
