"""Attitude (quaternion error, yaw de-prioritised) -> body rates -> torques, shaped like PX4's
mc_att_control and mc_rate_control. Rates and torques are body FRD (rad/s, N m)."""

from __future__ import annotations

import math

from .limits import ControlLimits
from .mathutil import Quat, quat_conj, quat_from_matrix, quat_mul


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
        w, x, y, z = quat_mul(quat_conj(q), q_sp)
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        lim = self.limits
        p = max(-lim.rollpitch_rate_max, min(lim.rollpitch_rate_max, 2.0 * self.k_rp * x))
        qr = max(-lim.rollpitch_rate_max, min(lim.rollpitch_rate_max, 2.0 * self.k_rp * y))
        r = max(-lim.yaw_rate_max, min(lim.yaw_rate_max, 2.0 * self.k_yaw * z + yaw_rate_ff))
        return p, qr, r


class RateControl:
    """Rate PI with derivative on measurement; output is a torque, scaled by the inertia."""

    def __init__(self, inertia: tuple[float, float, float]):
        self.inertia = inertia
        self.kp = (18.0, 18.0, 8.0)
        self.ki = (8.0, 8.0, 2.0)
        self.kd = (0.25, 0.25, 0.0)
        self.reset()

    def reset(self) -> None:
        self.integ = [0.0, 0.0, 0.0]
        self._prev = (0.0, 0.0, 0.0)

    def update(self, dt: float, rates: tuple[float, float, float], sp: tuple[float, float, float],
               integrate: bool = True) -> tuple[float, float, float]:
        ix, iy, iz = self.inertia
        p, q, r = rates
        # The three axes written out: this runs every physics frame, where a loop over lists costs
        # more than the arithmetic.
        kp, ki, kd, integ = self.kp, self.ki, self.kd, self.integ
        pp, pq, pr = self._prev
        ep, eq, er = sp[0] - p, sp[1] - q, sp[2] - r
        if integrate:
            integ[0] = max(-3.0, min(3.0, integ[0] + ki[0] * ep * dt))
            integ[1] = max(-3.0, min(3.0, integ[1] + ki[1] * eq * dt))
            integ[2] = max(-3.0, min(3.0, integ[2] + ki[2] * er * dt))
        ux = kp[0] * ep + integ[0] - kd[0] * ((p - pp) / dt)
        uy = kp[1] * eq + integ[1] - kd[1] * ((q - pq) / dt)
        uz = kp[2] * er + integ[2] - kd[2] * ((r - pr) / dt)
        self._prev = rates
        # Gyroscopic term w x I w keeps fast yawing from coupling into roll/pitch.
        return (ix * ux + (iz - iy) * q * r, iy * uy + (ix - iz) * p * r, iz * uz + (iy - ix) * p * q)
