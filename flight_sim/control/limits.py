"""Limits of the flight controller (PX4 parameter names in the comments), SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class ControlLimits:
    xy_speed: float = 5.0                   # MPC_XY_VEL_MAX / MPC_XY_CRUISE: the paper's cruise speed v
    z_speed_up: float = 2.0                 # MPC_Z_VEL_MAX_UP
    z_speed_down: float = 1.5               # MPC_Z_VEL_MAX_DN
    xy_accel: float = 3.0                   # MPC_ACC_HOR
    z_accel: float = 3.0                    # MPC_ACC_UP_MAX
    tilt_max: float = math.radians(35.0)    # MPC_TILTMAX_AIR
    yaw_rate_max: float = math.radians(60.0)        # MPC_YAWRAUTO_MAX
    rollpitch_rate_max: float = math.radians(220.0)  # MC_ROLLRATE_MAX / MC_PITCHRATE_MAX
    thrust_min: float = 0.08                # MPC_THR_MIN, fraction of full thrust
    thrust_max: float = 0.95                # MPC_THR_MAX
    gimbal_rate_max: float = math.radians(90.0)     # gimbal slew limit (MNT_RATE-like)
