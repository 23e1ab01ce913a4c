"""Position -> velocity -> acceleration/thrust vector, shaped like PX4's mc_pos_control.

In: time step dt (s), state in world NED (m, m/s), a :class:`Setpoint` (NaN = that axis not set).
Out: the thrust force vector in NED (N) and the yaw setpoint (rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..physics.model import GRAVITY
from .limits import ControlLimits

NAN = math.nan


@dataclass
class Setpoint:
    """A trajectory setpoint in world NED. Position wins over velocity per axis; NaN = free."""
    n: float = NAN
    e: float = NAN
    d: float = NAN
    vn: float = NAN
    ve: float = NAN
    vd: float = NAN
    yaw: float = NAN        # rad, NED heading
    yaw_rate: float = NAN   # rad/s, used when yaw is NaN
    # Attitude offboard (SET_ATTITUDE_TARGET): body->NED quaternion and/or FRD body rates (rad/s)
    # with a collective thrust 0..1 of full thrust; when set, the position loop is bypassed.
    attitude: tuple[float, float, float, float] | None = None
    body_rates: tuple[float, float, float] | None = None
    thrust: float = NAN
    # Acceleration NED (m/s^2): flown alone on an axis with no position or velocity (PX4's offboard
    # acceleration control), a feedforward otherwise.
    an: float = NAN
    ae: float = NAN
    ad: float = NAN

    def copy(self) -> "Setpoint":
        return Setpoint(self.n, self.e, self.d, self.vn, self.ve, self.vd, self.yaw, self.yaw_rate,
                        self.attitude, self.body_rates, self.thrust, self.an, self.ae, self.ad)

    @property
    def is_attitude(self) -> bool:
        return self.thrust == self.thrust and (self.attitude is not None or self.body_rates is not None)


def _nz(v: float) -> float:
    return v if v == v else 0.0


class PositionControl:
    # PX4 defaults: MPC_XY_P 0.95, MPC_Z_P 1.0, MPC_XY_VEL_P/I_ACC 1.8/0.4, MPC_Z_VEL_P/I_ACC 4/2.
    def __init__(self, mass_kg: float, max_total_thrust_n: float, limits: ControlLimits):
        self.mass = mass_kg
        self.max_thrust = max_total_thrust_n
        self.limits = limits
        self.kp_xy, self.kp_z = 0.95, 1.0
        self.kv_xy, self.ki_xy = 1.8, 0.4
        self.kv_z, self.ki_z = 4.0, 2.0
        # Deceleration used to shape the approach: below the acceleration limit, so the velocity
        # setpoint's slew never lags the position error and the vehicle does not overshoot.
        self.brake_xy, self.brake_z = 1.5, 1.2
        # Per-mass drag of the JSBSim airframe: 0.3 N/(m/s) and 0.5 rho CdS = 0.0306 N/(m/s)^2.
        self.drag_linear = 0.3 / mass_kg
        self.drag_quadratic = 0.5 * 1.225 * 0.05 / mass_kg
        self.reset()

    def reset(self) -> None:
        self.int_n = self.int_e = self.int_d = 0.0
        self.vsp_n = self.vsp_e = self.vsp_d = 0.0   # slew-limited velocity setpoint

    def reset_velocity_setpoint(self, vn: float, ve: float, vd: float) -> None:
        self.vsp_n, self.vsp_e, self.vsp_d = vn, ve, vd

    def update(self, dt: float, n: float, e: float, d: float, vn: float, ve: float, vd: float,
               sp: Setpoint) -> tuple[float, float, float]:
        lim = self.limits
        # Horizontal velocity setpoint.
        if sp.n == sp.n and sp.e == sp.e:
            en, ee = sp.n - n, sp.e - e
            dist = math.hypot(en, ee)
            ff_n, ff_e = _nz(sp.vn), _nz(sp.ve)
            if dist > 1e-6:
                speed = min(lim.xy_speed, self.kp_xy * dist, math.sqrt(2.0 * self.brake_xy * dist))
                wn, we = en / dist * speed + ff_n, ee / dist * speed + ff_e
            else:
                wn, we = ff_n, ff_e
        elif sp.vn != sp.vn and sp.ve != sp.ve and (sp.an == sp.an or sp.ae == sp.ae):
            # Acceleration only: the velocity setpoint integrates it (and the loop below flies it).
            wn, we = self.vsp_n + _nz(sp.an) * dt, self.vsp_e + _nz(sp.ae) * dt
        else:
            wn, we = _nz(sp.vn), _nz(sp.ve)
        h = math.hypot(wn, we)
        if h > lim.xy_speed:
            wn, we = wn / h * lim.xy_speed, we / h * lim.xy_speed
        # Vertical velocity setpoint (down positive).
        if sp.d == sp.d:
            ez = sp.d - d
            mag = min(self.kp_z * abs(ez), math.sqrt(2.0 * self.brake_z * abs(ez)))
            wd = math.copysign(mag, ez) + _nz(sp.vd)
        elif sp.vd != sp.vd and sp.ad == sp.ad:
            wd = self.vsp_d + sp.ad * dt
        else:
            wd = _nz(sp.vd)
        wd = max(-lim.z_speed_up, min(lim.z_speed_down, wd))
        # Slew the velocity setpoint at the acceleration limits; the slew is the acceleration feedforward.
        dn, de = wn - self.vsp_n, we - self.vsp_e
        dh = math.hypot(dn, de)
        step = lim.xy_accel * dt
        if dh > step:
            dn, de = dn / dh * step, de / dh * step
        self.vsp_n += dn
        self.vsp_e += de
        dz = max(-lim.z_accel * dt, min(lim.z_accel * dt, wd - self.vsp_d))
        self.vsp_d += dz
        # Only part of the slew as feedforward: the tilt needs ~0.2 s to follow, and full feedforward
        # carries the velocity past its limit when the slew stops.
        afn, afe, afd = 0.5 * dn / dt, 0.5 * de / dt, 0.5 * dz / dt
        if sp.an == sp.an or sp.ae == sp.ae or sp.ad == sp.ad:
            # A commanded acceleration is the feedforward itself, in full.
            afn, afe, afd = (sp.an if sp.an == sp.an else afn, sp.ae if sp.ae == sp.ae else afe,
                             sp.ad if sp.ad == sp.ad else afd)
        # Velocity PID -> acceleration.
        evn, eve, evd = self.vsp_n - vn, self.vsp_e - ve, self.vsp_d - vd
        # Drag feedforward from the airframe's known drag (linear rotor drag + quadratic body drag),
        # so cruise reaches the commanded speed without waiting for the slow integrator.
        vs = math.hypot(self.vsp_n, self.vsp_e)
        kd = self.drag_linear + self.drag_quadratic * vs
        an = afn + self.kv_xy * evn + self.int_n + kd * self.vsp_n
        ae = afe + self.kv_xy * eve + self.int_e + kd * self.vsp_e
        ad = afd + self.kv_z * evd + self.int_d
        # Thrust force in NED: m (a - g).
        fn, fe, fd = self.mass * an, self.mass * ae, self.mass * (ad - GRAVITY)
        # Vertical first (PX4's priority), then the tilt limit and the remaining thrust go to horizontal.
        up = -fd
        t_min, t_max = lim.thrust_min * self.max_thrust, lim.thrust_max * self.max_thrust
        sat_z = False
        if up < t_min:
            up, sat_z = t_min, True
        elif up > t_max:
            up, sat_z = t_max, True
        hmax = min(up * math.tan(lim.tilt_max), math.sqrt(max(0.0, t_max * t_max - up * up)))
        fh = math.hypot(fn, fe)
        sat_xy = fh > hmax
        if sat_xy:
            fn, fe = fn / fh * hmax, fe / fh * hmax
        # Integrate only while not saturated (anti-windup), clamped to a tenth of g per axis.
        ki_lim = 0.3 * GRAVITY
        if not sat_xy:
            self.int_n = max(-ki_lim, min(ki_lim, self.int_n + self.ki_xy * evn * dt))
            self.int_e = max(-ki_lim, min(ki_lim, self.int_e + self.ki_xy * eve * dt))
        if not sat_z:
            self.int_d = max(-ki_lim, min(ki_lim, self.int_d + self.ki_z * evd * dt))
        return fn, fe, -up
