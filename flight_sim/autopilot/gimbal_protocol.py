"""Gimbal protocol v2 on the wire: the autopilot (compid 1) is the manager of one gimbal device that
speaks no MAVLink itself; here are its set messages (GIMBAL_MANAGER_SET_ATTITUDE / _SET_PITCHYAW).

The device and who may steer it are gimbal.py's; the DO_GIMBAL_MANAGER_* commands are in commands.py,
the gimbal's information and status messages in streams.py.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..control.mathutil import euler_from_quat

GIMBAL_DEVICE_ID = 1          # a non-MAVLink gimbal device (1..6) attached to the autopilot's manager
# Either flag asks for a yaw that holds its heading over the ground.
_YAW_LOCK_FLAGS = mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK | mavlink.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME


def is_our_gimbal(device_id) -> bool:
    """A gimbal_device_id that addresses this gimbal: 0 (all), the device's id, or the manager's compid."""
    return device_id in (0, GIMBAL_DEVICE_ID, mavlink.MAV_COMP_ID_AUTOPILOT1)


class GimbalProtocol:
    def __init__(self, ep):
        self.v = ep.v

    def handlers(self) -> dict:
        return {"GIMBAL_MANAGER_SET_ATTITUDE": self._on_set_attitude,
                "GIMBAL_MANAGER_SET_PITCHYAW": self._on_set_pitchyaw}

    def _steered(self, m):
        """The gimbal, where ``m`` addresses it and its sender may steer it (else None)."""
        g = self.v.gimbal
        if self.v.has_mount and is_our_gimbal(m.gimbal_device_id) and g.allowed(m.get_srcSystem(), m.get_srcComponent()):
            return g
        return None

    def _on_set_attitude(self, m) -> None:
        g = self._steered(m)
        if g is None:
            return
        q = list(m.q)
        lock = bool(m.flags & _YAW_LOCK_FLAGS)
        if all(math.isfinite(x) for x in q) and abs(sum(x * x for x in q) - 1.0) < 0.1:
            _, pitch, yaw = euler_from_quat(tuple(q))
            g.command_angles(math.degrees(pitch), math.degrees(yaw), lock)
        elif all(math.isnan(x) for x in q):
            g.command_rates(math.degrees(m.angular_velocity_y), math.degrees(m.angular_velocity_z))

    def _on_set_pitchyaw(self, m) -> None:
        g = self._steered(m)
        if g is None:
            return
        lock = bool(m.flags & _YAW_LOCK_FLAGS)
        if math.isfinite(m.pitch) or math.isfinite(m.yaw):
            g.command_angles(math.degrees(m.pitch), math.degrees(m.yaw), lock)
        else:
            g.command_rates(math.degrees(m.pitch_rate), math.degrees(m.yaw_rate))
