"""Warm-up samples from mission logs: what the forward-looking networks are trained on.

One sample per executed RC command: the RC's (state, action) of the ``command`` record at timestep k,
the robot's (state, action) of the robot's next ``report`` (the task that command started), and the
reward terms of the timestep that report opened or joined, when the shared reward of the chain is
observed. Raw terms are returned: the caller fits a :class:`Normaliser` on them and weighs them with mu.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from .state import ROBOT_ACTIONS, RobotState, rc_features, robot_features

TERM_KEYS = ("eta", "constr", "time_s", "ap")


@dataclass
class Samples:
    rc: np.ndarray        # M x 13 raw RC RFNN inputs
    robot: np.ndarray     # M x 11 raw robot RFNN inputs
    terms: np.ndarray     # M x 4 raw reward terms (eta, P_constr, P_T in s, sum AP)

    def __len__(self) -> int:
        return len(self.terms)


def _robot_action(decision: str) -> np.ndarray:
    for a in ROBOT_ACTIONS:
        if a.label == decision:
            return a.vector()
    raise ValueError(f"unknown decision {decision!r}")


def from_records(records: Iterable[dict]) -> Samples:
    """The samples of one mission's records (commands never followed by a report are skipped)."""
    pending: dict[int, dict] = {}
    pairs: list[tuple[dict, dict]] = []
    rewards: dict[int, dict] = {}
    for rec in records:
        kind = rec["type"]
        if kind == "command":
            pending[rec["robot"]] = rec
        elif kind == "report" and rec["task_k"] > 0 and rec["decision"] and rec["robot"] in pending:
            pairs.append((pending.pop(rec["robot"]), rec))
        elif kind == "timestep":
            rewards[rec["k"]] = rec["reward"]
    rc_rows, robot_rows, term_rows = [], [], []
    for cmd, rep in pairs:
        reward = rewards.get(rep["k"])
        if reward is None:
            continue
        state = RobotState(rep["yaw_deg"], rep["tilt_deg"], rep["cpu_freq_ratio"], rep["distance_to_rc_m"],
                           rep["bandwidth_hz"], rep["rate_bps"], rep.get("prev_scs", 0.0), rep.get("prev_elapsed_s", 0.0))
        rc_rows.append(rc_features(np.array(cmd["rc_state"]), np.array(cmd["action"]))[0])
        robot_rows.append(robot_features(state, _robot_action(rep["decision"]))[0])
        term_rows.append([reward[k] for k in TERM_KEYS])
    return Samples(np.array(rc_rows).reshape(-1, 13), np.array(robot_rows).reshape(-1, 11),
                   np.array(term_rows, dtype=np.float64).reshape(-1, 4))


def concatenate(parts: Iterable[Samples]) -> Samples:
    parts = list(parts)
    return Samples(np.vstack([p.rc for p in parts]), np.vstack([p.robot for p in parts]),
                   np.vstack([p.terms for p in parts]))
