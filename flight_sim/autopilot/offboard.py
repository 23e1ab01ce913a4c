"""Setpoints streamed over the link, as PX4's offboard mode (and ArduPilot's GUIDED) takes them:
SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT and SET_ATTITUDE_TARGET; and the sticks
of MANUAL_CONTROL, PX4's other input from a client, flown in position mode by the navigator.

A setpoint becomes a world-frame :class:`Setpoint` for the navigator (``Vehicle.offboard_setpoint``):
NaN leaves an axis free, Inf anywhere or nothing to fly drops the message, targets are clamped
inside the fence.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..control import Setpoint
from . import frames

NAN = math.nan
INT16_MAX = 32767          # MANUAL_CONTROL: an axis that is not there

# SET_POSITION_TARGET_* type_mask: the bits that ignore a field.
_POS_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_POS_IGNORE_ALL = _POS_IGNORE[0] | _POS_IGNORE[1] | _POS_IGNORE[2]
_YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
# SET_ATTITUDE_TARGET type_mask
_ROLL_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_PITCH_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_YAW_BODY_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
_RATES_IGNORE = _ROLL_RATE_IGNORE | _PITCH_RATE_IGNORE | _YAW_BODY_RATE_IGNORE
_THROTTLE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


def _yaw_and_rate(m, mask: int) -> tuple[float, float]:
    yaw = m.yaw if not mask & _YAW_IGNORE and math.isfinite(m.yaw) else NAN
    yaw_rate = m.yaw_rate if not mask & _YAW_RATE_IGNORE and math.isfinite(m.yaw_rate) else NAN
    return yaw, yaw_rate


class Offboard:
    def __init__(self, ep):
        self.ep = ep
        self.v = ep.v

    def handlers(self) -> dict:
        return {"SET_POSITION_TARGET_LOCAL_NED": self._on_local, "SET_POSITION_TARGET_GLOBAL_INT": self._on_global,
                "SET_ATTITUDE_TARGET": self._on_attitude, "MANUAL_CONTROL": self._on_manual_control}

    def _on_local(self, m) -> None:
        v = self.v
        mask = m.type_mask
        use_pos = [not mask & b for b in _POS_IGNORE]
        use_vel = [not mask & b for b in _VEL_IGNORE]
        use_acc = [not mask & b for b in _ACC_IGNORE]
        pos = [m.x, m.y, m.z]
        vel = [m.vx, m.vy, m.vz]
        acc = [m.afx, m.afy, m.afz]
        vals = ([p for p, u in zip(pos, use_pos) if u] + [x for x, u in zip(vel, use_vel) if u]
                + [a for a, u in zip(acc, use_acc) if u])
        if any(math.isinf(x) for x in vals):
            return
        yaw, yaw_rate = _yaw_and_rate(m, mask)
        frame = m.coordinate_frame
        s = v.body.state
        n, e, d = [pos[i] if use_pos[i] and math.isfinite(pos[i]) else NAN for i in range(3)]
        vn, ve, vd = [vel[i] if use_vel[i] and math.isfinite(vel[i]) else NAN for i in range(3)]
        an, ae, ad = [acc[i] if use_acc[i] and math.isfinite(acc[i]) else NAN for i in range(3)]
        if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            # heading-aligned, positions relative to the vehicle
            cy, sy = math.cos(s.yaw), math.sin(s.yaw)
            if n == n or e == e:
                fn, fe = (n if n == n else 0.0), (e if e == e else 0.0)
                wx, wy = s.x + sy * fn + cy * fe, s.y + cy * fn - sy * fe
            else:
                wx = wy = NAN
            world = (wx, wy, s.z - d if d == d else NAN)
            if vn == vn or ve == ve:
                fn, fe = (vn if vn == vn else 0.0), (ve if ve == ve else 0.0)
                vn, ve = cy * fn - sy * fe, sy * fn + cy * fe
            if an == an or ae == ae:
                fn, fe = (an if an == an else 0.0), (ae if ae == ae else 0.0)
                an, ae = cy * fn - sy * fe, sy * fn + cy * fe
            if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED and yaw == yaw:
                yaw = s.yaw + yaw
        elif frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
            world = (s.x + e if e == e else NAN, s.y + n if n == n else NAN, s.z - d if d == d else NAN)
        elif frame == mavlink.MAV_FRAME_LOCAL_NED:
            wx, wy, wz = v.local_to_world(n if n == n else 0.0, e if e == e else 0.0, d if d == d else 0.0)
            world = (wx if e == e else NAN, wy if n == n else NAN, wz if d == d else NAN)
        else:
            return
        self._apply(world, (vn, ve, vd), yaw, yaw_rate, (an, ae, ad))

    def _on_global(self, m) -> None:
        v = self.v
        mask = m.type_mask
        if m.coordinate_frame not in frames.GLOBAL:
            return
        use_pos = not mask & _POS_IGNORE_ALL
        vals = [m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.alt]
        if any(math.isinf(x) for x in vals):
            return
        world = (NAN, NAN, NAN)
        if use_pos:
            lat, lon = m.lat_int / 1e7, m.lon_int / 1e7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or not math.isfinite(m.alt):
                return
            x, y, _ = v.geo.to_local(lat, lon, 0.0)
            if m.coordinate_frame in frames.RELATIVE_ALT:
                z = v.home[2] + m.alt
            elif m.coordinate_frame in frames.TERRAIN_ALT:
                z = v.terrain_at(x, y) + m.alt
            else:
                z = m.alt - v.geo.alt0_m
            world = (x, y, z)
        vel = tuple(x if not mask & b and math.isfinite(x) else NAN for x, b in zip((m.vx, m.vy, m.vz), _VEL_IGNORE))
        acc = tuple(x if not mask & b and math.isfinite(x) else NAN for x, b in zip((m.afx, m.afy, m.afz), _ACC_IGNORE))
        yaw, yaw_rate = _yaw_and_rate(m, mask)
        self._apply(world, vel, yaw, yaw_rate, acc)

    def _on_attitude(self, m) -> None:
        """SET_ATTITUDE_TARGET: type_mask bits 1/2/4 ignore the body rates, 64 the thrust, 128 the attitude."""
        mask = m.type_mask
        if mask & _THROTTLE_IGNORE:
            return      # PX4 needs a thrust with an attitude or rate setpoint
        thrust = m.thrust
        if not math.isfinite(thrust):
            return
        att = None
        if not mask & _ATTITUDE_IGNORE:
            q = tuple(m.q)
            n2 = sum(x * x for x in q)
            if not all(math.isfinite(x) for x in q) or not 0.5 < n2 < 1.5:
                return
            k = 1.0 / math.sqrt(n2)
            att = tuple(x * k for x in q)
        rates = None
        if (mask & _RATES_IGNORE) != _RATES_IGNORE:
            r = (m.body_roll_rate if not mask & _ROLL_RATE_IGNORE else 0.0,
                 m.body_pitch_rate if not mask & _PITCH_RATE_IGNORE else 0.0,
                 m.body_yaw_rate if not mask & _YAW_BODY_RATE_IGNORE else 0.0)
            if not all(math.isfinite(x) for x in r):
                return
            rates = r
        if att is None and rates is None:
            return
        self.v.offboard_setpoint(Setpoint(attitude=att, body_rates=rates, thrust=max(0.0, min(1.0, thrust))))

    def _apply(self, world, vel, yaw, yaw_rate, acc=(NAN, NAN, NAN)) -> None:
        v = self.v
        x, y, z = world
        vn, ve, vd = vel
        an, ae, ad = acc
        if not any(a == a for a in (x, y, z, vn, ve, vd, an, ae, ad)):
            return   # no position, velocity or acceleration to fly (a heading alone is no trajectory): ignored
        if x == x and y == y:
            x, y, _ = v.fence_clamp(x, y, 0.0)
        if z == z:
            z = v.fence_clamp(v.fence_lo[0] + 1, v.fence_lo[1] + 1, z)[2]
        sp = Setpoint(n=y, e=x, d=-z if z == z else NAN, vn=vn, ve=ve, vd=vd,
                      yaw=yaw, yaw_rate=yaw_rate, an=an, ae=ae, ad=ad)
        v.offboard_setpoint(sp)

    def _on_manual_control(self, m) -> None:
        """A joystick over MAVLink (QGroundControl's, MAVSDK's manual_control): x pitch, y roll, r yaw in
        -1000..1000, z throttle 0..1000 with 500 the centre, as PX4 reads them; INT16_MAX marks an
        axis as absent (centred)."""
        v = self.v
        if m.target != self.ep.sysid or v.flavour.name != "px4" or int(v.params.get("COM_RC_IN_MODE", 3)) in (0, 4):
            return
        if v.failures.rc_off:
            return      # an injected RC signal loss: the sticks never arrive
        axes = []
        for value, centre in ((m.x, 0), (m.y, 0), (m.z, 500), (m.r, 0)):
            if value == INT16_MAX:
                value = centre
            if centre:
                value = 2 * value - 1000      # throttle 0..1000 -> -1000..1000
            axes.append(max(-1.0, min(1.0, value / 1000.0)))
        v.sticks, v.sticks_t = tuple(axes), v.t
