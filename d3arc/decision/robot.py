"""The robot side of the decision core in a few calls, for the agent process.

Per timestep k at which the RC commanded robot r:
1. ``res = draw_resources(config, r, k)`` and the link rate from ``d3arc.channel`` with ``res.bandwidth_hz``
   and ``res.shadowing_db``;
2. ``state = robot_state(config, res, yaw, tilt, distance, rate, eta_prev, T_prev)`` after the move;
3. ``action = choose_detection(policy, state, stream(seed, "robot_choice", r, k))``;
4. ``detection_times(config, action, res, rate)`` -> (computation s, transmission s) to charge;
5. after the SCS, ``cfa_tracker.observe(scs)`` says whether to broadcast a CFA;
6. in CFA: ``cfa_move(...)`` picks the next move among N candidates by P_CFA.
"""

from __future__ import annotations

from d3arc.config import Config

from .actions import ActionRanges, Bounds, CandidateSet, sample_candidates
from .cfa import CfaCall, choose_cfa_candidate, should_call_for_aid
from .rng import Resources, stream
from .state import RobotAction, RobotState
from .timing import window_computation_time_s, window_transmission_time_s


def robot_state(config: Config, resources: Resources, yaw_deg: float, tilt_deg: float, distance_to_rc_m: float,
                rate_bps: float, eta_prev: float, timestep_prev_s: float) -> RobotState:
    return RobotState(yaw_deg=float(yaw_deg), tilt_deg=float(tilt_deg),
                      cpu_freq_ratio=resources.cpu_freq_ratio(config), distance_to_rc_m=float(distance_to_rc_m),
                      bandwidth_hz=resources.bandwidth_hz, rate_bps=float(rate_bps), eta_prev=float(eta_prev),
                      timestep_prev_s=float(timestep_prev_s))


def detection_times(config: Config, action: RobotAction, resources: Resources, rate_bps: float,
                    in_cfa: bool = False, frame_bytes: int | None = None) -> tuple[float, float]:
    """(T_computation, T_transmission) of this window: one of them is 0, as the RC's time is negligible."""
    if action.offload:
        return 0.0, window_transmission_time_s(config, rate_bps, in_cfa, frame_bytes)
    return window_computation_time_s(config, action.model, resources.cpu_freq_hz, in_cfa), 0.0


class CfaTracker:
    """A robot's best SCS so far and the CFA trigger rule applied to each new SCS."""

    def __init__(self, config: Config):
        self.eta_cfa, self.eta_min = config.d3arc.eta_cfa, config.d3arc.eta_min
        self.best: float | None = None

    def observe(self, eta: float) -> bool:
        """Record one SCS; True when it should be broadcast as a call for aid."""
        call = should_call_for_aid(eta, self.best, self.eta_cfa, self.eta_min)
        self.best = eta if self.best is None else max(self.best, eta)
        return call


def cfa_move(config: Config, robot_id: int, timestep: int, position_m, yaw_deg: float, tilt_deg: float,
             call: CfaCall, bounds: Bounds, ranges: ActionRanges | None = None) -> tuple[int, CandidateSet]:
    """A CFA robot's own motion: N candidates drawn as the RC draws them, the lowest P_CFA chosen.

    ``timestep`` is the robot's own step counter while it is in CFA (the RC sends it no commands then);
    its streams are separate from the RC's, so the draws do not depend on who decides.
    """
    seed = config.mission.seed
    cands = sample_candidates(stream(seed, "cfa_candidates", robot_id, timestep), config.d3arc.candidates,
                              position_m, yaw_deg, tilt_deg, ranges or ActionRanges.from_config(config), bounds)
    i = choose_cfa_candidate(cands, position_m, call, config.d3arc.cfa_lambda,
                             stream(seed, "cfa_choice", robot_id, timestep))
    return i, cands
