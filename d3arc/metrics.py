"""The mission summary (summary.json) computed from the mission log records.

Input: the records of one mission.jsonl, in order (``mission_start``, ``report``, ``command``,
``timestep``, ``cfa``, ``cfa_exit``, ``remote_detection``, ``robot_lost``, ``mission_end``; see
rc_station/README.md for their fields). Output: a JSON-ready dict. All times are mission-clock seconds.

Definitions (the paper's metrics table, per mission):
- ``mission_duration_s``: T_total = end - t_1, t_1 the start of the first timestep (the first robot ready).
- ``tufd_s``: time until the first valid detection, from t_1 to the first report with SCS >= eta_min that is
  not known to be a false positive (None if there was none).
- ``false_positive``: the mission ended in success while the fire was not in the view of the robot whose
  confidence ended it. Ground truth is the window's largest fire share: the readiness report carries it for
  every window (onboard or offloaded), an offloaded window's ``remote_detection`` too (the frames the RC
  got); where neither has it (an older agent, or a real camera, whose frames carry no ground truth) the
  field is None: unknown, never counted as a false positive (``false_positive_word`` says "unknown").
- ``mscs``: the mission's stable confidence score, read as the highest cooperative SCS eta_k it reached.
- ``movement_time_s`` / ``computation_time_s`` / ``transmission_time_s``: summed over every robot's tasks,
  as the robots reported them (modelled computation and transmission, measured movement).
- look-forward accuracy (d3arc, d3ar): each decision chain (``d3arc.decision.samples.chains``: a command
  with its robot's next report of a task, and the chain's own reward terms) gives the RC network's
  estimate (from the command) and the robot network's (from the report), compared with the chain's
  normalised reward without AP, the networks' training target.
  Per robot ``lfa_rc_mae`` / ``lfa_robot_mae`` over its ``lfa_pairs``, and ``lfa`` = the mean over its
  networks of max(0, 1 - MAE / MAE^max) * 100; ``mlfa`` = the mean ``lfa`` of the robots with a pair.
  MAE^max (``lfa_mae_max``) is the training step's reference in the ``mission_start`` record (see
  docs/design.md, "Look-forward accuracy"); without it the MAEs stand alone and ``lfa_unavailable`` says
  why there is no LFA.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Iterable

from d3arc.decision.reward import Normaliser, RewardTerms, mutual_reward
from d3arc.decision.samples import chains

# The two forward-looking networks, as look-forward.json and the summary name them.
LFA_NETWORKS = ("rc", "robot")


def window_fire_share(frames) -> float | None:
    """The largest ground-truth fire share over a window's frames (``comms.messages.Frame``), None if empty
    or if any frame has none (a real camera's): a maximum over part of a window could call a window that
    saw the fire one that did not, and so a real success a false positive."""
    shares = [f.fire_share for f in frames]
    if not shares or any(s is None for s in shares):
        return None
    return max(float(s) for s in shares)


def fire_in_view(fire_share_max: float | None) -> bool | None:
    """Whether a window saw the fire at all (any flame pixel in any frame); None where it is unknown."""
    return None if fire_share_max is None else fire_share_max > 0


def false_positive_word(summary: dict) -> str:
    """``summary.json``'s verdict in a word: "yes", "no", or "unknown" (a success without ground truth)."""
    if not summary.get("success"):
        return "no"
    fp = summary.get("false_positive")
    return "unknown" if fp is None else ("yes" if fp else "no")


def read_log(path: str | Path) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def load_mae_max(path: str | Path) -> dict[str, float] | None:
    """MAE^max of each network from the training step's ``look-forward.json`` (``{"mae_max": {"rc": ..,
    "robot": ..}, ...}``): None when there is no such file, ValueError when it has no usable values."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        mae_max = json.loads(path.read_text(encoding="utf-8"))["mae_max"]
        reference = {kind: float(mae_max[kind]) for kind in LFA_NETWORKS}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} has no mae_max of both networks ({type(exc).__name__}: {exc})") from None
    if not all(math.isfinite(v) and v > 0 for v in reference.values()):
        raise ValueError(f"{path}: mae_max must be positive and finite, got {reference}")
    return reference


def look_forward_pairs(records: list[dict]) -> tuple[list[tuple[int, dict[str, float | None], float]], int]:
    """(robot, {network: estimate or None}, observed rr without AP) of each decision chain, and how many
    chains were left out because the mission's rewards were not normalised.

    The chains and their reward terms are the warm-up samples' (``d3arc.decision.samples.chains``), and
    the observed reward is the networks' training target made of them, so the error is measured on
    what the networks were trained to estimate."""
    start = next((r for r in records if r["type"] == "mission_start"), {})
    stats, mu = start.get("reward_normaliser"), start.get("reward_mu")
    found = chains(records)
    if not stats or not mu:
        return [], len(found)
    normaliser = Normaliser(**stats)
    pairs = [(c.report["robot"], {"rc": c.command.get("estimate"), "robot": c.report.get("estimate")},
              mutual_reward(RewardTerms(*c.terms), mu, normaliser, use_ap=False)) for c in found]
    return pairs, 0


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def look_forward_accuracy(records: list[dict], n_robots: int, mae_max: dict[str, float] | None) -> dict:
    """Per robot its pairs, each network's MAE and its LFA (percent); the MLFA; why there is none."""
    pairs, unnormalised = look_forward_pairs(records)
    robots = {}
    for r in range(n_robots):
        mine = [(est, observed) for robot, est, observed in pairs
                if robot == r and any(v is not None for v in est.values())]
        mae = {kind: _mean([abs(est[kind] - observed) for est, observed in mine if est[kind] is not None])
               for kind in LFA_NETWORKS}
        scores = [max(0.0, 1.0 - mae[kind] / mae_max[kind]) * 100.0 for kind in LFA_NETWORKS
                  if mae_max is not None and mae[kind] is not None]
        robots[r] = {"lfa_pairs": len(mine), "lfa_rc_mae": mae["rc"], "lfa_robot_mae": mae["robot"],
                     "lfa": _mean(scores)}
    mlfa = _mean([v["lfa"] for v in robots.values() if v["lfa"] is not None])
    unavailable = None
    if mlfa is None:
        if not any(r.get("estimate") is not None for r in records if r["type"] in ("command", "report")):
            unavailable = "no network estimates in this mission (its strategy runs no forward-looking networks)"
        elif mae_max is None:
            unavailable = "no MAE^max reference (look-forward.json) beside the networks"
        elif unnormalised and not pairs:
            unavailable = "rewards not normalised (no reward-normaliser.json beside the networks)"
        else:
            unavailable = "no command paired with a report and its timestep's reward"
    return {"robots": robots, "mlfa": mlfa, "unavailable": unavailable}


def summarise(records: Iterable[dict]) -> dict:
    records = list(records)
    start = next((r for r in records if r["type"] == "mission_start"), {})
    end = next((r for r in records if r["type"] == "mission_end"), None)
    eta_min = start.get("eta_min", 0.75)
    limited = set(start.get("limited", []))
    n_robots = start.get("robots", 0)
    reports = [r for r in records if r["type"] == "report"]
    timesteps = [r for r in records if r["type"] == "timestep"]
    # Ground truth per (robot, task timestep): the RC's view of an offloaded window, then the robot's own
    # report, which has it for onboard windows as well (and the same frames for offloaded ones).
    fire_seen = {(r["robot"], r["task_k"]): r.get("fire_share_max") for r in records
                 if r["type"] == "remote_detection"}
    for r in reports:
        if r.get("fire_share_max") is not None:
            fire_seen[(r["robot"], r["task_k"])] = r["fire_share_max"]

    t_first = end.get("t_first") if end else (timesteps[0]["t_start"] if timesteps else None)
    t_end = end["t"] if end else (timesteps[-1]["t_end"] if timesteps else None)
    duration = (t_end - t_first) if t_first is not None and t_end is not None else 0.0

    def in_view(rep: dict) -> bool | None:
        return fire_in_view(fire_seen.get((rep["robot"], rep["task_k"])))

    tufd = None
    for rep in reports:
        if rep["task_k"] > 0 and rep["scs"] >= eta_min and in_view(rep) is not False:
            tufd = rep["t"] - t_first
            break

    success = bool(end and end["success"])
    false_positive = None if success else False
    if success and end.get("completed_by") is not None:
        last = [r for r in reports if r["robot"] == end["completed_by"] and r["task_k"] > 0]
        if last:
            seen = in_view(last[-1])
            false_positive = None if seen is None else not seen

    lfa = look_forward_accuracy(records, n_robots, start.get("lfa_mae_max"))
    per_robot = {}
    for r in range(n_robots):
        mine = [x for x in reports if x["robot"] == r and x["task_k"] > 0]
        decisions = [x["decision"] for x in mine]
        per_robot[str(r)] = {
            "limited_detection": r in limited,
            "tasks": len(mine),
            "offloads": decisions.count("offload"),
            "onboard_full": decisions.count("full"),
            "onboard_quantized": decisions.count("quantized"),
            "max_scs": max((x["scs"] for x in mine), default=0.0),
            "movement_time_s": sum(x["motion_s"] for x in mine),
            "computation_time_s": sum(x["computation_s"] for x in mine),
            "transmission_time_s": sum(x["transmission_s"] for x in mine),
            "sensing_time_s": sum(x["sensing_s"] for x in mine),
            "cfa_steps": sum(1 for x in mine if x.get("in_cfa")),
            **({k: v for k, v in end["robots"].get(str(r), {}).items() if k in ("lost", "lost_because", "cfa_sent", "hovers",
                                                                               "commands")} if end else {}),
            **lfa["robots"][r],
        }
    return {
        "mission": start.get("mission"),
        "strategy": start.get("strategy"),
        "seed": start.get("seed"),
        "end_reason": end["reason"] if end else "unfinished",
        "success": success,
        "false_positive": false_positive,
        "mission_duration_s": duration,
        "tufd_s": tufd,
        "mscs": max((t["eta_k"] for t in timesteps), default=0.0),
        "movement_time_s": sum(p["movement_time_s"] for p in per_robot.values()),
        "computation_time_s": sum(p["computation_time_s"] for p in per_robot.values()),
        "transmission_time_s": sum(p["transmission_time_s"] for p in per_robot.values()),
        "time_limit_reached": bool(end and end["reason"] == "time_limit"),
        "timesteps": len(timesteps),
        "cfa_calls": sum(1 for r in records if r["type"] == "cfa"),
        "mlfa": lfa["mlfa"],
        "lfa_mae_max": start.get("lfa_mae_max"),
        "lfa_unavailable": lfa["unavailable"],
        "robots": per_robot,
    }


def write_summary(records: Iterable[dict], path: str | Path, extra: dict | None = None) -> dict:
    """summarise(records), with ``extra`` (what the writer knows beyond the records), saved to ``path``."""
    summary = {**summarise(records), **(extra or {})}
    save_summary(summary, path)
    return summary


def save_summary(summary: dict, path: str | Path) -> None:
    """summary.json as every writer of it writes it."""
    Path(path).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
