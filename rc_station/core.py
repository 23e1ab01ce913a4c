"""The RC's mission logic as a state machine: messages and times in, commands and log records out.

No Zenoh and no clock here (``station.py`` wires those), so the logic is tested message by message and
depends only on what it is given: the same inputs give the same outputs and the same mission log.

Timesteps (paper, System Model): a readiness report that arrives more than ``tl`` after the start
t_k of the open timestep opens timestep k+1 and closes k (T(k) = t_{k+1} - t_k); a report within ``tl``
joins k. Each ready robot gets its stage-1 decision at once, from what is known when it arrives
(eta_{k-1}, T(k-1), its own last SCS), without waiting for the others; its command carries eta_{k-1}
and T(k-1) on, as the robot state needs them and only the RC knows them. When k closes, its record is
written with R_k, eta_k = max of the SCS the reports of R_k carried (an offloaded window's SCS is the
RC's own result, so the RC's term of the paper's max is in it), and rr_k:
    P_constr = max(0, eta_min - eta_k) + the bound violations of the commands issued at k,
    P_T = T(k), AP = the sum of the area-prioritization penalties of the commands issued at k.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from comms.messages import Cfa, DetectionResult, MotionCommand, ReadinessReport
from d3arc.config import Config
from d3arc.decision import (ActionRanges, Bounds, CfaCall, EarlyCompletion, RcContext, RcState, RegionHistory,
                            RewardTerms, constraint_penalty, cooperative_confidence, hover_candidate,
                            limited_detection_robots, mechanisms, needs_networks, rc_policy,
                            sample_candidates, stream)
from d3arc.decision.cfa import distance_m
from d3arc.decision.policies import decide_motion
from d3arc.decision.reward import Normaliser, reward_record
from d3arc.decision.rfnn import LOOK_FORWARD_FILE, NETWORKS_DIR, NORMALISER_FILE
from d3arc.metrics import load_mae_max

logger = logging.getLogger("rc_station")

# The RC has no terrain map. A robot's geofence floor is half the take-off altitude below where it
# reported ready after take-off (i.e. half the take-off altitude above its home), the same floor the
# agent keeps for its own CFA moves; LiDAR obstacle avoidance guards the rest.
FLOOR_SHARE_OF_ALTITUDE = 0.5


@dataclass
class Outputs:
    """What one input made the RC do; ``station.py`` carries it out in this order."""

    commands: list[MotionCommand] = field(default_factory=list)
    detections: list[DetectionResult] = field(default_factory=list)
    relays: list[tuple[int, Cfa]] = field(default_factory=list)
    ended: bool = False

    def extend(self, other: "Outputs") -> "Outputs":
        self.commands += other.commands
        self.detections += other.detections
        self.relays += other.relays
        self.ended = self.ended or other.ended
        return self


@dataclass
class Track:
    """What the RC knows of one robot."""

    robot: int
    limited: bool
    early: EarlyCompletion
    position: tuple[float, float, float] | None = None
    yaw_deg: float = 0.0
    tilt_deg: float = 0.0
    distance_to_rc_m: float = 0.0
    in_cfa: bool = False
    lost: bool = False
    lost_because: str = ""       # what the robot said when it left (RobotOut), if it could
    cfa_call: CfaCall | None = None
    last_task: int = -1
    bounds: Bounds | None = None
    last_command: MotionCommand | None = None
    stats: dict = field(default_factory=lambda: {"reports": 0, "commands": 0, "hovers": 0, "cfa_sent": 0,
                                                 "cfa_steps": 0, "remote_detections": 0})


@dataclass
class Timestep:
    k: int
    t_start: float
    eta_prev: float
    duration_prev_s: float
    ready: list[int] = field(default_factory=list)
    scores: dict[int, float] = field(default_factory=dict)
    violations: list[float] = field(default_factory=list)
    ap: list[float] = field(default_factory=list)


class RcCore:
    """The RC of one mission. ``log(record)`` receives each mission.jsonl record, in order."""

    def __init__(self, config: Config, log: Callable[[dict], None], models_dir: str | Path = NETWORKS_DIR,
                 policy=None, t_start: float = 0.0):
        self.config = config
        self.d = config.d3arc
        self.strategy = config.mission.strategy
        self.mech = mechanisms(self.strategy)
        self.policy = policy if policy is not None else rc_policy(self.strategy, config, models_dir)
        self.normaliser = self._normaliser(Path(models_dir))
        self.lfa_mae_max = self._lfa_reference(Path(models_dir)) if needs_networks(self.strategy) else None
        self.log = log
        self.seed = config.mission.seed
        self.limited = limited_detection_robots(config)
        self.tracks = {r: Track(r, r in self.limited, EarlyCompletion.from_config(config))
                       for r in range(config.mission.robots)}
        self.history = RegionHistory(self.d.region_size_m)
        self.base_ranges = ActionRanges.from_config(config)
        self.open: Timestep | None = None
        self.k = 0
        self.t_first: float | None = None
        self.eta_closed = 0.0
        self.duration_closed = 0.0
        self.ended = False
        self.end_reason = ""
        self.success = False
        self.cfa_seen: set[tuple[int, int]] = set()
        self.log({"type": "mission_start", "t": float(t_start), "mission": config.mission.name,
                  "strategy": self.strategy, "seed": self.seed, "robots": config.mission.robots,
                  "limited": list(self.limited), "time_limit_s": config.mission.time_limit_s,
                  "eta_min": self.d.eta_min, "mechanisms": dataclasses.asdict(self.mech),
                  "lfa_mae_max": self.lfa_mae_max, "reward_mu": [float(m) for m in self.d.reward_mu],
                  # The statistics the rewards are normalised with, so the summary can score a chain's
                  # own reward (d3arc.decision.samples.chains) from the log alone.
                  "reward_normaliser": dataclasses.asdict(self.normaliser) if self.normaliser else None})

    def _normaliser(self, models_dir: Path) -> Normaliser | None:
        path = models_dir / NORMALISER_FILE
        return Normaliser.load(path) if path.is_file() else None

    def _lfa_reference(self, models_dir: Path) -> dict[str, float] | None:
        # The LFA's MAE^max goes into the log so that the summary is a function of the records alone; a
        # missing or unreadable reference only leaves the LFA out (it is an evaluation aid).
        try:
            return load_mae_max(models_dir / LOOK_FORWARD_FILE)
        except ValueError as exc:
            logger.warning("no look-forward accuracy for this mission: %s", exc)
            return None

    # ------------------------------------------------------------------------------------ inputs
    def on_report(self, rep: ReadinessReport, t: float) -> Outputs:
        """A robot finished its task (or, with ``timestep`` 0, finished taking off) and is ready."""
        out = Outputs()
        tr = self.tracks.get(rep.robot)
        if self.ended or tr is None or tr.lost:
            return out
        if rep.timestep <= tr.last_task:
            # A report already counted, sent again (the agent repeats its last one when it loses sight
            # of the RC): answer with the same command, so it is not left waiting, and count nothing.
            if tr.last_command is not None and not tr.in_cfa:
                out.commands.append(tr.last_command)
            return out
        tr.last_task = rep.timestep
        if tr.bounds is None:
            floor = float(rep.position_m[2]) - FLOOR_SHARE_OF_ALTITUDE * self.config.mission.altitude_m
            tr.bounds = Bounds.world(self.config, floor_m=max(0.0, floor))
        tr.position = tuple(float(v) for v in rep.position_m)
        tr.yaw_deg, tr.tilt_deg = float(rep.yaw_deg), float(rep.gimbal_tilt_deg)
        tr.distance_to_rc_m = float(rep.distance_to_rc_m)
        tr.stats["reports"] += 1
        ts = self._timestep_for(t)
        completed_task = rep.timestep > 0
        scs = float(rep.scs) if completed_task else 0.0
        ts.ready.append(rep.robot)
        ts.scores[rep.robot] = scs
        if completed_task:
            region = self.history.visit(tr.position, scs)
        else:
            region = self.history.region_of(tr.position)
        if tr.in_cfa and not rep.in_cfa:
            self._log_event("cfa_exit", t, robot=rep.robot, k=ts.k)
        tr.in_cfa = bool(rep.in_cfa) and self.mech.cfa
        if tr.in_cfa:
            tr.stats["cfa_steps"] += 1
        self.log({"type": "report", "t": t, "k": ts.k, "robot": rep.robot, "task_k": rep.timestep,
                  "decision": rep.decision, "scs": scs, "position": list(tr.position), "yaw_deg": tr.yaw_deg,
                  "tilt_deg": tr.tilt_deg, "region": list(region), "distance_to_rc_m": tr.distance_to_rc_m,
                  "cpu_freq_ratio": rep.cpu_freq_ratio, "bandwidth_hz": rep.bandwidth_hz, "rate_bps": rep.rate_bps,
                  "prev_scs": rep.prev_scs, "prev_elapsed_s": rep.prev_elapsed_s,
                  "motion_s": rep.motion_s, "sensing_s": rep.sensing_s, "computation_s": rep.computation_s,
                  "transmission_s": rep.transmission_s, "ready_at_s": rep.ready_at_s, "in_cfa": tr.in_cfa,
                  "fire_share_max": rep.fire_share_max, "estimate": rep.estimate})
        return out.extend(self._decide(tr, ts, scs, completed_task, t))

    def on_remote_detection(self, robot: int, timestep: int, confidences: Sequence[float], scs: float,
                            t: float, fire_share: float | None = None) -> Outputs:
        """The Full CNN's result on an offloaded window: the robot gets its SCS (capped for a
        limited-detection robot, whose sensing the cap models wherever the window is processed)."""
        out = Outputs()
        tr = self.tracks.get(robot)
        if self.ended or tr is None:
            return out
        capped = tr.limited and scs > self.config.mission.limited_detection_cap
        value = min(scs, self.config.mission.limited_detection_cap) if tr.limited else scs
        tr.stats["remote_detections"] += 1
        self._log_event("remote_detection", t, robot=robot, task_k=timestep, frames=len(confidences),
                        scs=float(value), raw_scs=float(scs), capped=capped, fire_share_max=fire_share)
        out.detections.append(DetectionResult(robot=robot, timestep=timestep, source="rc", model="full",
                                              confidences=tuple(float(c) for c in confidences),
                                              scs=float(value), computed_at_s=float(t)))
        return out

    def on_cfa(self, cfa: Cfa, t: float) -> Outputs:
        """A call-for-aid reached the RC: log it and relay it to the robots out of the sender's range."""
        out = Outputs()
        if self.ended or (cfa.sender, cfa.timestep) in self.cfa_seen:
            return out
        self.cfa_seen.add((cfa.sender, cfa.timestep))
        sender = self.tracks.get(cfa.sender)
        if sender is not None:
            sender.stats["cfa_sent"] += 1
        relayed = []
        if self.mech.cfa:
            for r, tr in sorted(self.tracks.items()):
                if r == cfa.sender or tr.lost or tr.position is None:
                    continue
                # The RC knows positions only from reports; a robot it believes in range already heard
                # the broadcast, and an agent ignores a relay of a call it has (sender, timestep).
                if distance_m(tr.position, cfa.position_m) > self.config.network.cfa_radius_m:
                    relayed.append(r)
                    out.relays.append((r, cfa))
        self._log_event("cfa", t, sender=cfa.sender, task_k=cfa.timestep, position=list(cfa.position_m),
                        yaw_deg=cfa.yaw_deg, confidence=cfa.confidence, relayed_to=relayed,
                        active=self.mech.cfa)
        return out

    def on_robot_lost(self, robot: int, t: float, reason: str = "") -> Outputs:
        """Robot ``robot`` is gone: its token went, or it said so (``reason``: its own words)."""
        out = Outputs()
        tr = self.tracks.get(robot)
        if tr is not None and reason and not tr.lost_because:
            tr.lost_because = reason     # also after the end: the summary still says why
        if self.ended or tr is None or tr.lost:
            return out
        tr.lost = True
        self._log_event("robot_lost", t, robot=robot, **({"reason": reason} if reason else {}))
        if all(x.lost for x in self.tracks.values()):
            self.end(t, "no_robots")
            out.ended = True
        return out

    def on_time(self, t: float) -> Outputs:
        """Called whenever time passes: ends the mission at the time limit (T_total > t_thr)."""
        out = Outputs()
        # Compared with deadline() itself: t - t_first can round just below the limit at t == deadline(),
        # and then the RC would wait for a time it already has, freezing the lockstep clock.
        if not self.ended and t >= self.deadline():
            self.end(t, "time_limit")
            out.ended = True
        return out

    def deadline(self) -> float:
        """The mission time at which the time limit ends the mission (inf before the first timestep)."""
        return math.inf if self.t_first is None else self.t_first + self.config.mission.time_limit_s

    # ------------------------------------------------------------------------------------ inside
    def _timestep_for(self, t: float) -> Timestep:
        if self.open is not None and t - self.open.t_start <= self.d.time_tolerance_s:
            return self.open
        if self.open is not None:
            self._close(t)
        if self.t_first is None:
            self.t_first = t
        self.k += 1
        self.open = Timestep(self.k, t, self.eta_closed, self.duration_closed)
        return self.open

    def _close(self, t_next: float) -> None:
        ts = self.open
        duration = t_next - ts.t_start
        eta_k = cooperative_confidence(ts.scores.values())
        terms = RewardTerms(eta=eta_k, constr=constraint_penalty(eta_k, self.d.eta_min, ts.violations),
                            time=duration, ap=float(sum(ts.ap)))
        self.log({"type": "timestep", "k": ts.k, "t_start": ts.t_start, "t_end": t_next, "duration_s": duration,
                  "ready": ts.ready, "scores": {str(r): s for r, s in ts.scores.items()}, "eta_k": eta_k,
                  "eta_prev": ts.eta_prev, "duration_prev_s": ts.duration_prev_s,
                  "reward": reward_record(terms, self.d.reward_mu, self.normaliser)})
        self.eta_closed, self.duration_closed = eta_k, duration
        self.open = None

    def _decide(self, tr: Track, ts: Timestep, scs: float, completed_task: bool, t: float) -> Outputs:
        out = Outputs()
        scale, branch, hover = (1.0, 1.0, 1.0), "", False
        if completed_task and self.mech.early_completion:
            step = tr.early.step(scs)
            scale, branch, hover = step.scale, step.branch, step.hover
            if step.complete:
                self.end(t, "success", completed_by=tr.robot)
                out.ended = True
                return out
        elif completed_task and scs >= self.d.eta_min:
            # Without early completion the mission ends at k*, the first timestep with eta_k >= eta_min.
            self.end(t, "success", completed_by=tr.robot)
            out.ended = True
            return out
        if tr.in_cfa:
            # CFA robots move on their own and the RC must not contradict them; their confidences still
            # count for early completion, so a reliable detection on the way can end the mission.
            return out
        state = RcState(*tr.position, tr.yaw_deg, tr.tilt_deg, tr.distance_to_rc_m, ts.eta_prev,
                        ts.duration_prev_s)
        if hover:
            cands = hover_candidate(tr.position, tr.yaw_deg, tr.tilt_deg, tr.bounds)
        else:
            ranges = self.base_ranges.scaled(scale)
            cands = sample_candidates(stream(self.seed, "candidates", tr.robot, ts.k), self.d.candidates,
                                      tr.position, tr.yaw_deg, tr.tilt_deg, ranges, tr.bounds)
        ap_all = self.history.penalties(cands.targets, self.d.eta_min, self.d.rho)
        # A hover's one candidate goes through the policy too: every policy picks it, and a network policy
        # gives its estimate of it for the look-forward accuracy.
        ctx = RcContext(stream(self.seed, "rc_choice", tr.robot, ts.k), ap_all if self.mech.coverage else None)
        choice = decide_motion(self.policy, state, cands, ctx)
        index = choice.index
        action = cands.actions[index]
        target = cands.targets[index]
        heading = float(cands.headings_deg[index])
        violation, ap = float(cands.violation[index]), float(ap_all[index])
        ts.violations.append(violation)
        ts.ap.append(ap)
        tr.stats["commands"] += 1
        tr.stats["hovers"] += int(hover)
        cmd = MotionCommand(robot=tr.robot, timestep=ts.k, position_m=tuple(float(v) for v in target),
                            position_is_offset=False, yaw_deg=heading, yaw_is_offset=False,
                            gimbal_tilt_deg=float(action[4]), speed_factor=1.0, issued_at_s=float(t),
                            eta_prev=float(ts.eta_prev), timestep_prev_s=float(ts.duration_prev_s))
        self.log({"type": "command", "t": t, "k": ts.k, "robot": tr.robot, "kind": "hover" if hover else "move",
                  "rc_state": state.vector().tolist(), "action": [float(a) for a in action],
                  "target": [float(v) for v in target], "heading_deg": heading, "ap": ap, "violation": violation,
                  "early": branch, "scale": list(scale), "estimate": choice.estimate})
        tr.last_command = cmd
        out.commands.append(cmd)
        return out

    def _log_event(self, kind: str, t: float, **fields) -> None:
        self.log({"type": kind, "t": t, **fields})

    def end(self, t: float, reason: str, completed_by: int | None = None) -> None:
        """End the mission (idempotent): close the open timestep and write the end record."""
        if self.ended:
            return
        if self.open is not None:
            self._close(t)
        self.ended, self.end_reason, self.success = True, reason, reason == "success"
        self.log({"type": "mission_end", "t": t, "reason": reason, "success": self.success,
                  "completed_by": completed_by, "k": self.k, "t_first": self.t_first,
                  "regions_visited": len(self.history),
                  "robots": {str(r): {"limited": tr.limited, "lost": tr.lost,
                                      **({"lost_because": tr.lost_because} if tr.lost_because else {}), **tr.stats}
                             for r, tr in sorted(self.tracks.items())}})


def remote_scs(detector, frames: Sequence[np.ndarray]) -> tuple[list[float], float]:
    """Run the RC's Full CNN on one window: per-frame confidences and their SCS."""
    from detectors import stable_confidence_score

    if not frames:
        return [], 0.0
    conf = [float(c) for c in detector.predict(list(frames))]
    return conf, stable_confidence_score(conf)
