"""The paper's states and actions, and their encodings as RFNN inputs.

Units at this interface: metres, degrees, hertz, bit/s, seconds. Positions are the world frame of
``flight_sim`` (ENU: x east, y north, z up); yaw is the NED heading (0 = north, clockwise); gimbal tilt
is degrees below the horizon (0 horizon .. 90 straight down). The encodings carry these raw values:
feature scaling belongs to the trained network (:class:`d3arc.decision.rfnn.Rfnn` stores the input mean
and spread it was fitted with), so a network file and its scaling can never drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ROBOT_STATE_FIELDS = ("yaw_deg", "tilt_deg", "cpu_freq_ratio", "distance_to_rc_m", "bandwidth_hz",
                      "rate_bps", "eta_prev", "timestep_prev_s")
RC_STATE_FIELDS = ("x_m", "y_m", "z_m", "yaw_deg", "tilt_deg", "distance_to_rc_m", "eta_prev",
                   "timestep_prev_s")
RC_ACTION_FIELDS = ("dx_m", "dy_m", "dz_m", "dyaw_deg", "tilt_deg")

# The two onboard CNNs in the order of the one-hot; "full" is also the RC's model.
ONBOARD_MODELS = ("full", "quantized")


@dataclass(frozen=True)
class RobotState:
    """S_{k,r}: what a robot sees after it has executed the RC's motion command at timestep k.

    ``eta_prev`` is the cooperative SCS eta_{k-1} and ``timestep_prev_s`` the duration T(k-1) of the
    previous global timestep; both come from the RC with the motion command (a robot cannot know them).
    """

    yaw_deg: float
    tilt_deg: float
    cpu_freq_ratio: float      # f_{k,r} / f_max, in (0, 1]
    distance_to_rc_m: float
    bandwidth_hz: float
    rate_bps: float            # achievable rate d_{k,r}
    eta_prev: float
    timestep_prev_s: float

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, f) for f in ROBOT_STATE_FIELDS], dtype=np.float64)


@dataclass(frozen=True)
class RcState:
    """S_{RC,k}: the RC's view of robot r when r becomes ready at timestep k (pose from its last report)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_deg: float
    tilt_deg: float
    distance_to_rc_m: float
    eta_prev: float
    timestep_prev_s: float

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, f) for f in RC_STATE_FIELDS], dtype=np.float64)

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.z_m], dtype=np.float64)


@dataclass(frozen=True)
class RobotAction:
    """A_{k,r} = {o_{k,r}, l_{k,r}}: offload, or run ``model`` on board (``model`` is None when offloading)."""

    offload: bool
    model: str | None

    def __post_init__(self):
        if self.offload and self.model is not None:
            raise ValueError("an offloaded window runs the RC's model; model must be None")
        if not self.offload and self.model not in ONBOARD_MODELS:
            raise ValueError(f"onboard model must be one of {ONBOARD_MODELS}, got {self.model!r}")

    def vector(self) -> np.ndarray:
        """[offload flag, one-hot(full), one-hot(quantized)]; an offload has an all-zero one-hot."""
        v = np.zeros(1 + len(ONBOARD_MODELS))
        if self.offload:
            v[0] = 1.0
        else:
            v[1 + ONBOARD_MODELS.index(self.model)] = 1.0
        return v

    @property
    def label(self) -> str:
        return "offload" if self.offload else self.model


# Every robot action, in a fixed order: the robot evaluates all of them (the paper's "all possible actions").
ROBOT_ACTIONS: tuple[RobotAction, ...] = (RobotAction(True, None),
                                          *(RobotAction(False, m) for m in ONBOARD_MODELS))


def robot_action_matrix() -> np.ndarray:
    """The robot's candidates as rows of the 3-value action encoding, in ``ROBOT_ACTIONS`` order."""
    return np.stack([a.vector() for a in ROBOT_ACTIONS])


def robot_features(state: RobotState | np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Robot RFNN inputs: one row of 11 values (8 state + 3 action) per row of ``actions``."""
    return _join(state, actions, 8, 3)


def rc_features(state: RcState | np.ndarray, actions: np.ndarray) -> np.ndarray:
    """RC RFNN inputs: one row of 13 values (8 state + dx, dy, dz, dyaw, tilt) per row of ``actions``."""
    return _join(state, actions, 8, 5)


def _join(state, actions: np.ndarray, n_state: int, n_action: int) -> np.ndarray:
    s = state.vector() if hasattr(state, "vector") else np.asarray(state, dtype=np.float64)
    a = np.atleast_2d(np.asarray(actions, dtype=np.float64))
    if s.shape != (n_state,) or a.shape[1] != n_action:
        raise ValueError(f"expected a state of {n_state} and actions of {n_action} values, "
                         f"got {s.shape} and {a.shape}")
    return np.hstack([np.broadcast_to(s, (len(a), n_state)), a])
