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
  got); where neither has it (an older agent) the field is None.
- ``mscs``: the mission's stable confidence score, read as the highest cooperative SCS eta_k it reached.
- ``movement_time_s`` / ``computation_time_s`` / ``transmission_time_s``: summed over every robot's tasks,
  as the robots reported them (modelled computation and transmission, measured movement).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable


def window_fire_share(frames) -> float | None:
    """The largest ground-truth fire share over a window's frames (``comms.messages.Frame``), None if empty."""
    return max((float(f.fire_share) for f in frames), default=None)


def fire_in_view(fire_share_max: float | None) -> bool | None:
    """Whether a window saw the fire at all (any flame pixel in any frame); None where it is unknown."""
    return None if fire_share_max is None else fire_share_max > 0


def read_log(path: str | Path) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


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
        "robots": per_robot,
    }


def write_summary(records: Iterable[dict], path: str | Path) -> dict:
    summary = summarise(records)
    save_summary(summary, path)
    return summary


def save_summary(summary: dict, path: str | Path) -> None:
    """summary.json as every writer of it writes it."""
    Path(path).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
