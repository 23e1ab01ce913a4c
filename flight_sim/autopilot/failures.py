"""Failure injection, as PX4 SITL's ``failure`` command and MAV_CMD_INJECT_FAILURE give it: with
SYS_FAILURE_EN = 1 a client can turn a motor, the GPS, the battery, the RC or the MAVLink signal off and
back on (FAILURE_TYPE_OFF / FAILURE_TYPE_OK); without it the command is DENIED, as PX4 does.

What each failure does here:
- motor OFF (param3: instance 1..4, 0 all): that rotor gets no command; the vehicle loses control.
- GPS OFF: no fix and no position estimate; in the air PX4's failsafe lands it where it is.
- battery OFF: the pack reads empty (0 %), so the emergency battery failsafe lands it; OK cannot refill it.
- RC signal OFF: MANUAL_CONTROL is ignored (sticks absent: position mode holds, as without sticks).
- MAVLink signal OFF: the vehicle stops sending on every link (a GCS sees it fall silent) and still
  listens, so that FAILURE_TYPE_OK can bring it back.
Other units and failure types are UNSUPPORTED.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .commander import ACCEPTED, CRITICAL, DENIED, UNSUPPORTED, WARNING

OFF, OK = mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_OK
MOTOR, GPS = mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_UNIT_SENSOR_GPS
BATTERY, RC, MAVLINK = (mavlink.FAILURE_UNIT_SYSTEM_BATTERY, mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL,
                        mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL)
UNIT_NAMES = {MOTOR: "motor", GPS: "gps", BATTERY: "battery", RC: "rc_signal", MAVLINK: "mavlink_signal"}


class Failures:
    def __init__(self, vehicle):
        self.v = vehicle
        self.motors_off: set[int] = set()      # rotor indices 0..3
        self.gps_off = False
        self.rc_off = False
        self.mavlink_off = False
        self._mavlink_pending: bool | None = None

    def inject(self, unit: int, failure_type: int, instance: int) -> int:
        """One MAV_CMD_INJECT_FAILURE; its MAV_RESULT."""
        v = self.v
        if v.flavour.name != "px4":
            return UNSUPPORTED
        if not v.params.get("SYS_FAILURE_EN", 0):
            v.statustext(CRITICAL, "Failure injection disabled (SYS_FAILURE_EN)")
            return DENIED
        if unit not in UNIT_NAMES or failure_type not in (OFF, OK):
            return UNSUPPORTED
        off = failure_type == OFF
        if unit == MOTOR:
            n = len(v.qp.rotors)
            if not 0 <= instance <= n:
                return DENIED
            which = set(range(n)) if instance == 0 else {instance - 1}
            self.motors_off = self.motors_off | which if off else self.motors_off - which
        elif unit == GPS:
            self.gps_off = off
            v.commander.gps_failed(off, v.t)
        elif unit == BATTERY:
            if not off:
                return UNSUPPORTED        # a drained pack stays drained
            v.battery.remaining = 0.0
        elif unit == RC:
            self.rc_off = off
        else:
            # Taken once the command's ack is out (``settle``), or the client would never hear it.
            self._mavlink_pending = off
        v.statustext(WARNING, f"Failure injected: {UNIT_NAMES[unit]} {'off' if off else 'ok'}"
                     + (f" (instance {instance})" if unit == MOTOR and instance else ""))
        return ACCEPTED

    def settle(self) -> None:
        """Apply what had to wait for the command's ack (the MAVLink signal going off or on)."""
        if self._mavlink_pending is not None:
            self.mavlink_off, self._mavlink_pending = self._mavlink_pending, None

    def apply_motors(self, commands: list[float]) -> list[float]:
        if not self.motors_off:
            return commands
        return [0.0 if i in self.motors_off else c for i, c in enumerate(commands)]
