"""Warm-up samples from mission logs: what the forward-looking networks are trained on.

One sample per decision chain: an RC ``command`` to robot r at timestep k, r's stage-2 decision in its
next ``report`` (the task that command started), and the reward terms of that chain:

    eta       eta_k' of the timestep the report opened or joined (the cooperative confidence the task
              was part of: the max over every robot ready at k')
    constr    max(0, eta_min - eta_k') plus the command's own bound violation
    time_s    the chain's own duration, from the command to the report (the paper's T(k): its timestep
              holds the whole chain; the RC's timesteps are shorter when several robots fly)
    ap        the command's own area-prioritization penalty

The timestep records' own terms cannot serve: a timestep opened by reports holds the confidence of the
tasks that ended there but the violations and duration of the commands issued there, which are the
next chain's. Raw terms are returned: the caller fits a :class:`Normaliser` and weighs them with mu.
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


@dataclass(frozen=True)
class Chain:
    command: dict          # the RC's command record
    report: dict           # the robot's next report record (task_k > 0)
    terms: tuple[float, float, float, float]   # raw (eta, constr, time_s, ap), as TERM_KEYS


def chains(records: Iterable[dict]) -> list[Chain]:
    """The decision chains of one mission's records, in the order their reports arrived (commands never
    followed by a report, and reports whose timestep never closed, are left out)."""
    pending: dict[int, dict] = {}
    pairs: list[tuple[dict, dict]] = []
    eta: dict[int, float] = {}
    eta_min = 0.0
    for rec in records:
        kind = rec["type"]
        if kind == "mission_start":
            eta_min = float(rec["eta_min"])
        elif kind == "command":
            pending[rec["robot"]] = rec
        elif kind == "report" and rec["task_k"] > 0 and rec["decision"] and rec["robot"] in pending:
            pairs.append((pending.pop(rec["robot"]), rec))
        elif kind == "timestep":
            eta[rec["k"]] = float(rec["reward"]["eta"])
    out = []
    for cmd, rep in pairs:
        if rep["k"] not in eta:
            continue
        e = eta[rep["k"]]
        out.append(Chain(cmd, rep, (e, max(0.0, eta_min - e) + float(cmd["violation"]),
                                    float(rep["t"]) - float(cmd["t"]), float(cmd["ap"]))))
    return out


def from_records(records: Iterable[dict]) -> Samples:
    """The samples of one mission's records, one per decision chain."""
    rc_rows, robot_rows, term_rows = [], [], []
    for chain in chains(records):
        cmd, rep = chain.command, chain.report
        state = RobotState(rep["yaw_deg"], rep["tilt_deg"], rep["cpu_freq_ratio"], rep["distance_to_rc_m"],
                           rep["bandwidth_hz"], rep["rate_bps"], rep.get("prev_scs", 0.0), rep.get("prev_elapsed_s", 0.0))
        rc_rows.append(rc_features(np.array(cmd["rc_state"]), np.array(cmd["action"]))[0])
        robot_rows.append(robot_features(state, _robot_action(rep["decision"]))[0])
        term_rows.append(chain.terms)
    return Samples(np.array(rc_rows).reshape(-1, 13), np.array(robot_rows).reshape(-1, 11),
                   np.array(term_rows, dtype=np.float64).reshape(-1, 4))


def concatenate(parts: Iterable[Samples]) -> Samples:
    parts = list(parts)
    return Samples(np.vstack([p.rc for p in parts]), np.vstack([p.robot for p in parts]),
                   np.vstack([p.terms for p in parts]))
