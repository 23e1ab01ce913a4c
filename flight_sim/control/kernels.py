"""The control cascade's per-frame part, compiled (numba): attitude error -> body rates -> torques ->
rotor commands, for every 5 ms physics frame of every vehicle.

The same arithmetic as the plain-Python loops it replaced, in the same order and precision: when it
replaced them, a three-vehicle flight with a collision (tests/flight_sim/test_sim.py's) and a
whole mission (seed 2's mission.jsonl) came out the same to the last bit. ``_max`` and ``_min`` keep
Python's ``max(a, b)`` / ``min(a, b)`` (the first argument wins a tie, so a signed zero comes out as
Python gives it). The state a loop carries (the rate integrators, the last rates) lives in small
arrays the caller owns. In plain Python this part was a sixth of the physics thread's time.
"""

from __future__ import annotations

import math

import numba
import numpy as np

RATE_INTEGRATOR_LIMIT = 3.0


@numba.njit(cache=True, nogil=True, inline="always")
def _max(a, b):
    return b if b > a else a


@numba.njit(cache=True, nogil=True, inline="always")
def _min(a, b):
    return b if b < a else a


@numba.njit(cache=True, nogil=True, inline="always")
def _clamp(lo, hi, v):
    """Python's ``max(lo, min(hi, v))``."""
    return _max(lo, _min(hi, v))


@numba.njit(cache=True, nogil=True)
def attitude_rates(qw, qx, qy, qz, sw, sx, sy, sz, yaw_rate_ff, k_rp, k_yaw, rp_max, yaw_max):
    """Body-rate setpoint (p, q, r) from the attitude ``q`` to the setpoint ``s`` (PX4's mc_att_control:
    the error quaternion's vector part, the short way round, yaw with its own gain)."""
    aw, ax, ay, az = qw, -qx, -qy, -qz
    w = aw * sw - ax * sx - ay * sy - az * sz
    x = aw * sx + ax * sw + ay * sz - az * sy
    y = aw * sy - ax * sz + ay * sw + az * sx
    z = aw * sz + ax * sy - ay * sx + az * sw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    p = _clamp(-rp_max, rp_max, 2.0 * k_rp * x)
    q = _clamp(-rp_max, rp_max, 2.0 * k_rp * y)
    r = _clamp(-yaw_max, yaw_max, 2.0 * k_yaw * z + yaw_rate_ff)
    return p, q, r


@numba.njit(cache=True, nogil=True)
def rate_torques(dt, p, q, r, sp_p, sp_q, sp_r, kp, ki, kd, inertia, integ, prev, integrate):
    """Torques (N m, body FRD) of the rate PI with derivative on measurement, scaled by the inertia, plus
    the gyroscopic term; ``integ`` and ``prev`` (the integrators, the last rates) are updated in place."""
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    pp, pq, pr = prev[0], prev[1], prev[2]
    ep, eq, er = sp_p - p, sp_q - q, sp_r - r
    if integrate:
        lim = RATE_INTEGRATOR_LIMIT
        integ[0] = _clamp(-lim, lim, integ[0] + ki[0] * ep * dt)
        integ[1] = _clamp(-lim, lim, integ[1] + ki[1] * eq * dt)
        integ[2] = _clamp(-lim, lim, integ[2] + ki[2] * er * dt)
    ux = kp[0] * ep + integ[0] - kd[0] * ((p - pp) / dt)
    uy = kp[1] * eq + integ[1] - kd[1] * ((q - pq) / dt)
    uz = kp[2] * er + integ[2] - kd[2] * ((r - pr) / dt)
    prev[0], prev[1], prev[2] = p, q, r
    # Gyroscopic term w x I w keeps fast yawing from coupling into roll/pitch.
    return ix * ux + (iz - iy) * q * r, iy * uy + (ix - iz) * p * r, iz * uz + (iy - ix) * p * q


@numba.njit(cache=True, nogil=True)
def mix(thrust_n, tx, ty, tz, col_t0, col_rp, col_y, tmin, tmax, out):
    """Rotor speed commands (0..1) into ``out`` for a collective and body torques, with PX4's saturation
    priority: roll/pitch first, then the collective, then yaw (``mixer.Mixer``)."""
    n = col_y.shape[0]
    rp = np.empty(n)
    lo_rp = hi_rp = 0.0
    for i in range(n):
        v = tx * col_rp[i, 0] + ty * col_rp[i, 1]
        rp[i] = v
        if i == 0:
            lo_rp = hi_rp = v
        else:
            lo_rp = _min(lo_rp, v)
            hi_rp = _max(hi_rp, v)
    span = hi_rp - lo_rp
    room = tmax - tmin
    if span > room:
        k = room / span
        for i in range(n):
            rp[i] = rp[i] * k
        lo_rp, hi_rp = lo_rp * k, hi_rp * k
    # Shift the collective so roll/pitch fit between idle and full thrust (the collective column is uniform).
    base = thrust_n * col_t0
    base = _max(tmin - lo_rp, _min(tmax - hi_rp, base))
    # Yaw gets what headroom is left.
    s = 1.0
    for i in range(n):
        t = base + rp[i]
        v = tz * col_y[i]
        if v > 0.0:
            if t + v > tmax:
                s = _min(s, _max(0.0, (tmax - t) / v))
        elif v < 0.0 and t + v < tmin:
            s = _min(s, _max(0.0, (tmin - t) / v))
    inv = 1.0 / tmax
    for i in range(n):
        f = (base + rp[i] + s * (tz * col_y[i])) * inv
        out[i] = math.sqrt(f) if 0.0 < f < 1.0 else (1.0 if f >= 1.0 else 0.0)


@numba.njit(cache=True, nogil=True)
def frame(dt, roll, pitch, yaw, p, q, r, q_sp, yaw_rate_ff, thrust_ned, k_rp, k_yaw, rp_max, yaw_max, inertia, kp,
          ki, kd, integ, prev, col_t0, col_rp, col_y, tmin, tmax, out):
    """One frame of the cascade below the position loop (``FlightController.update``): the attitude of
    the Euler angles, its rate setpoint (gains ``k_rp``, ``k_yaw``, limits ``rp_max``, ``yaw_max``), the
    torques, the thrust along the body z axis, the mix into ``out``. Returns the collective (N)."""
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    rp_, rq_, rr_ = attitude_rates(w, x, y, z, q_sp[0], q_sp[1], q_sp[2], q_sp[3], yaw_rate_ff, k_rp, k_yaw, rp_max,
                                   yaw_max)
    tx, ty, tz = rate_torques(dt, p, q, r, rp_, rq_, rr_, kp, ki, kd, inertia, integ, prev, True)
    # Thrust along the current body z axis (third column of the body->NED rotation), as PX4 does.
    zn = 2.0 * (x * z + w * y)
    ze = 2.0 * (y * z - w * x)
    zd = 1.0 - 2.0 * (x * x + y * y)
    thrust = _max(0.0, -(thrust_ned[0] * zn + thrust_ned[1] * ze + thrust_ned[2] * zd))
    mix(thrust, tx, ty, tz, col_t0, col_rp, col_y, tmin, tmax, out)
    return thrust


def compile_all() -> None:
    """Compile (or load from the cache) every kernel (``scripts/bootstrap.sh``, at install)."""
    three = np.zeros(3)
    col_rp, col_y, out = np.zeros((4, 2)), np.zeros(4), np.zeros(4)
    frame(0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.array([1.0, 0.0, 0.0, 0.0]), 0.0, three, 6.5, 2.8, 3.8, 1.0,
          np.ones(3), three, three, three, np.zeros(3), np.zeros(3), 0.25, col_rp, col_y, 0.1, 8.0, out)
    attitude_rates(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 6.5, 2.8, 3.8, 1.0)
    rate_torques(0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, three, three, three, np.ones(3), np.zeros(3), np.zeros(3), True)
    mix(1.0, 0.0, 0.0, 0.0, 0.25, col_rp, col_y, 0.1, 8.0, out)
