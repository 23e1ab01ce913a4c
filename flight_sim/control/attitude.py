"""Attitude (quaternion error, yaw de-prioritised) -> body rates -> torques, shaped like PX4's
mc_att_control and mc_rate_control. Rates and torques are body FRD (rad/s, N m)."""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .limits import ControlLimits
from .mathutil import Quat, quat_from_matrix


def attitude_from_thrust(fn: float, fe: float, fd: float, yaw: float) -> Quat:
    """Desired attitude whose -z body axis points along the thrust force (NED) with heading yaw."""
    norm = math.sqrt(fn * fn + fe * fe + fd * fd)
    if norm < 1e-6:
        zn, ze, zd = 0.0, 0.0, 1.0
    else:
        zn, ze, zd = -fn / norm, -fe / norm, -fd / norm
    xcn, xce = math.cos(yaw), math.sin(yaw)
    # y_b = z_b x x_c (x_c has no down component)
    yn, ye, yd = -zd * xce, zd * xcn, zn * xce - ze * xcn
    yl = math.sqrt(yn * yn + ye * ye + yd * yd)
    if yl < 1e-6:   # thrust horizontal: any heading will do
        yn, ye, yd, yl = 0.0, 1.0, 0.0, 1.0
    yn, ye, yd = yn / yl, ye / yl, yd / yl
    xn, xe, xd = ye * zd - yd * ze, yd * zn - yn * zd, yn * ze - ye * zn
    return quat_from_matrix(xn, yn, zn, xe, ye, ze, xd, yd, zd)


class AttitudeControl:
    def __init__(self, limits: ControlLimits):
        self.limits = limits
        self.k_rp, self.k_yaw = 6.5, 2.8   # MC_ROLL_P / MC_PITCH_P, MC_YAW_P

    def update(self, q: Quat, q_sp: Quat, yaw_rate_ff: float = 0.0) -> tuple[float, float, float]:
        lim = self.limits
        return kernels.attitude_rates(*q, *q_sp, yaw_rate_ff, self.k_rp, self.k_yaw, lim.rollpitch_rate_max,
                                      lim.yaw_rate_max)


class RateControl:
    """Rate PI with derivative on measurement; output is a torque, scaled by the inertia (``kernels``)."""

    def __init__(self, inertia: tuple[float, float, float]):
        self.inertia = np.array(inertia, float)
        self.kp = np.array([18.0, 18.0, 8.0])
        self.ki = np.array([8.0, 8.0, 2.0])
        self.kd = np.array([0.25, 0.25, 0.0])
        self.integ = np.zeros(3)
        self.prev = np.zeros(3)      # the rates of the last update (derivative on measurement)

    def reset(self) -> None:
        self.integ[:] = 0.0
        self.prev[:] = 0.0

    def update(self, dt: float, rates: tuple[float, float, float], sp: tuple[float, float, float],
               integrate: bool = True) -> tuple[float, float, float]:
        return kernels.rate_torques(dt, rates[0], rates[1], rates[2], sp[0], sp[1], sp[2], self.kp, self.ki, self.kd,
                                    self.inertia, self.integ, self.prev, integrate)
