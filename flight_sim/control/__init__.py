"""Flight control shaped like PX4's multicopter stack: position -> velocity -> attitude -> rates -> mixer.

Contract (see flight_sim/README.md): ``FlightController.update(dt, state, setpoint, mode)`` with dt in
seconds, the body state (world ENU position/velocity, NED attitude, FRD rates, as
:class:`flight_sim.physics.BodyState`) and a :class:`Setpoint` in world NED returns the four rotor speed
commands (0..1, PX4 quad-X order).
"""

from __future__ import annotations

import numpy as np

from d3arc.angles import wrap_rad

from ..physics.model import QuadParams
from ..physics.quad import BodyState
from . import kernels
from .attitude import AttitudeControl, RateControl, attitude_from_thrust
from .limits import ControlLimits
from .mathutil import quat_from_euler
from .mixer import Mixer
from .position import PositionControl, Setpoint

__all__ = ["ControlLimits", "FlightController", "Setpoint"]


class FlightController:
    def __init__(self, params: QuadParams, limits: ControlLimits | None = None, position_every: int = 4):
        self.params = params
        # PX4 runs position control at the estimator's ~50 Hz and attitude/rate control faster; with
        # 200 Hz physics the position loop runs every 4th frame and its thrust vector is held between.
        self.position_every = max(1, int(position_every))
        self._frame = 0
        self._thrust_vec = (0.0, 0.0, 0.0)
        self._yaw_ff = 0.0
        self.limits = limits or ControlLimits()
        n = len(params.rotors)
        self.pos = PositionControl(params.mass_kg, params.max_thrust_n * n, self.limits)
        self.att = AttitudeControl(self.limits)
        self.rate = RateControl(params.inertia)
        self.mixer = Mixer(params.rotors, params.torque_per_thrust_m, params.max_thrust_n, params.idle_command)
        self.idle = [params.idle_command] * n
        self.off = [0.0] * n
        self.yaw_sp = 0.0
        self.thrust_n = 0.0   # last collective, for the land detector
        # What kernels.frame takes besides the attitude setpoint: the held thrust vector, the rotor commands.
        self._thrust_array = np.zeros(3)
        self._q_sp = np.array([1.0, 0.0, 0.0, 0.0])   # the attitude setpoint (w, x, y, z), held between position steps
        self._rotors = np.zeros(n)

    def reset(self, yaw: float) -> None:
        self.pos.reset()
        self.rate.reset()
        self.yaw_sp = yaw
        self._thrust_vec = (0.0, 0.0, 0.0)

    def update(self, dt: float, s: BodyState, sp: Setpoint, flying: bool) -> list[float]:
        """One control step. ``flying`` False gives armed idle (on the ground, loops reset)."""
        if not flying:
            self.pos.reset()
            self.rate.reset()
            self.yaw_sp = s.yaw
            self.thrust_n = 0.0
            self._thrust_vec = (0.0, 0.0, 0.0)
            return self.idle
        if sp.is_attitude:
            return self._attitude_offboard(dt, s, sp)
        if self._frame % self.position_every == 0 or self._thrust_vec == (0.0, 0.0, 0.0):
            pdt = dt * self.position_every
            if sp.yaw == sp.yaw:
                # Ramp the heading at the yaw-rate limit (PX4 does this in its trajectory setpoint) so
                # the attitude error stays mostly tilt and yawing never borrows the tilt budget.
                err = wrap_rad(sp.yaw - self.yaw_sp)
                step = self.limits.yaw_rate_max * pdt
                if abs(err) > step:
                    err = step if err > 0.0 else -step
                    yaw_ff = err / pdt
                else:
                    yaw_ff = 0.0
                self.yaw_sp = wrap_rad(self.yaw_sp + err)
            elif sp.yaw_rate == sp.yaw_rate:
                yr = max(-self.limits.yaw_rate_max, min(self.limits.yaw_rate_max, sp.yaw_rate))
                self.yaw_sp = wrap_rad(self.yaw_sp + yr * pdt)
                yaw_ff = yr
            else:
                yaw_ff = 0.0
            self._thrust_vec = self.pos.update(pdt, s.y, s.x, -s.z, s.vy, s.vx, -s.vz, sp)
            self._q_sp[:] = attitude_from_thrust(*self._thrust_vec, self.yaw_sp)
            self._yaw_ff = yaw_ff
            self._thrust_array[:] = self._thrust_vec
        self._frame += 1
        # Attitude -> rates -> torques -> rotors in one compiled call (kernels.frame), the thrust along
        # the current body z axis, as PX4 does, so a vehicle still rotating towards its setpoint does
        # not gain or lose height meanwhile.
        rate, mixer, att, lim = self.rate, self.mixer, self.att, self.limits
        self.thrust_n = kernels.frame(dt, s.roll, s.pitch, s.yaw, s.p, s.q, s.r, self._q_sp, self._yaw_ff,
                                      self._thrust_array, att.k_rp, att.k_yaw, lim.rollpitch_rate_max,
                                      lim.yaw_rate_max, rate.inertia, rate.kp, rate.ki, rate.kd, rate.integ, rate.prev,
                                      mixer.col_t[0], mixer.col_rp, mixer.col_y, mixer.tmin, mixer.tmax,
                                      self._rotors)
        return self._rotors.tolist()

    def _attitude_offboard(self, dt: float, s: BodyState, sp: Setpoint) -> list[float]:
        """PX4's offboard attitude / rate modes: the caller flies the thrust and the attitude."""
        lim = self.limits
        q = quat_from_euler(s.roll, s.pitch, s.yaw)
        if sp.attitude is not None:
            rate_sp = self.att.update(q, sp.attitude, 0.0)
            if sp.body_rates is not None:
                rate_sp = tuple(a + b for a, b in zip(rate_sp, sp.body_rates))
        else:
            rate_sp = sp.body_rates
        rmax, ymax = lim.rollpitch_rate_max, lim.yaw_rate_max
        rate_sp = (max(-rmax, min(rmax, rate_sp[0])), max(-rmax, min(rmax, rate_sp[1])),
                   max(-ymax, min(ymax, rate_sp[2])))
        torque = self.rate.update(dt, (s.p, s.q, s.r), rate_sp)
        total = self.params.max_thrust_n * len(self.params.rotors)
        thrust = total * max(0.0, min(lim.thrust_max, sp.thrust))
        self.thrust_n = thrust
        self.yaw_sp = s.yaw
        self.pos.reset_velocity_setpoint(s.vy, s.vx, -s.vz)
        self._thrust_vec = (0.0, 0.0, 0.0)
        return self.mixer.mix(thrust, *torque)
