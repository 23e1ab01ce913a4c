"""One 2-axis gimbal (pitch, yaw) and its manager, as gimbal protocol v2 describes them.

Angles at this interface are degrees; pitch 0 = horizon, -90 = straight down (the paper's camera tilt
is -pitch). Yaw is relative to the vehicle's heading in follow mode and to north in lock mode. The
device slews at its rate limits, so a commanded angle is reached after |delta| / rate seconds of
simulated time.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.angles import wrap_deg

# GIMBAL_DEVICE_FLAGS (GIMBAL_MANAGER_FLAGS has the same bits)
RETRACT, NEUTRAL = mavlink.GIMBAL_DEVICE_FLAGS_RETRACT, mavlink.GIMBAL_DEVICE_FLAGS_NEUTRAL
ROLL_LOCK, PITCH_LOCK = mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK, mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
YAW_LOCK = mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK
YAW_IN_VEHICLE_FRAME = mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
YAW_IN_EARTH_FRAME = mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME


class Gimbal:
    PITCH_MIN, PITCH_MAX = -90.0, 0.0
    YAW_MIN, YAW_MAX = -180.0, 180.0

    def __init__(self, pitch_rate_deg_s: float = 90.0, yaw_rate_deg_s: float = 90.0):
        self.pitch = 0.0            # current, deg
        self.yaw_rel = 0.0          # current, relative to vehicle heading, deg
        self.pitch_rate_max = pitch_rate_deg_s
        self.yaw_rate_max = yaw_rate_deg_s
        self.yaw_lock = False
        self._pitch_target: float | None = 0.0
        self._yaw_target: float | None = 0.0   # rel (follow) or north (lock)
        self._pitch_rate = 0.0                  # rate mode, deg/s
        self._yaw_rate = 0.0
        self.rate_pitch = 0.0                   # last actual angular rates, deg/s
        self.rate_yaw = 0.0
        # Manager: who controls it (0 = nobody, anyone may command)
        self.primary = (0, 0)
        self.secondary = (0, 0)
        # The region of interest (DO_SET_ROI_LOCATION, DO_SET_ROI): a world ENU point the gimbal keeps
        # pointing at as the vehicle flies, until ROI_NONE or another angle or rate command; with
        # roi_next the vehicle puts its navigator's target there every tick (ROI_WPNEXT), plus the
        # pitch/yaw offsets (deg) of DO_SET_ROI_WPNEXT_OFFSET.
        self.roi: tuple[float, float, float] | None = None
        self.roi_next = False
        self.roi_offsets = (0.0, 0.0)

    # -- commands --------------------------------------------------------------------------------
    def command_angles(self, pitch: float, yaw: float, lock: bool) -> bool:
        """Angles in degrees; NaN leaves that axis as it is. False for an unusable value (Inf).
        The latest input wins, as in PX4's gimbal: an angle command ends a region of interest."""
        if math.isinf(pitch) or math.isinf(yaw):
            return False
        self.clear_roi()
        self._set_angles(pitch, yaw, lock)
        return True

    def _set_angles(self, pitch: float, yaw: float, lock: bool) -> None:
        if pitch == pitch:
            self._pitch_target = max(self.PITCH_MIN, min(self.PITCH_MAX, pitch))
            self._pitch_rate = 0.0
        if yaw == yaw:
            self.yaw_lock = lock
            self._yaw_target = wrap_deg(yaw)
            self._yaw_rate = 0.0

    def command_rates(self, pitch_rate: float, yaw_rate: float) -> bool:
        """Rates in deg/s; NaN leaves the axis alone."""
        if math.isinf(pitch_rate) or math.isinf(yaw_rate):
            return False
        self.clear_roi()
        if pitch_rate == pitch_rate:
            self._pitch_target = None
            self._pitch_rate = max(-self.pitch_rate_max, min(self.pitch_rate_max, pitch_rate))
        if yaw_rate == yaw_rate:
            self._yaw_target = None
            self._yaw_rate = max(-self.yaw_rate_max, min(self.yaw_rate_max, yaw_rate))
        return True

    # -- region of interest ------------------------------------------------------------------------
    def set_roi(self, point: tuple[float, float, float] | None, next_waypoint: bool = False,
                offsets: tuple[float, float] = (0.0, 0.0)) -> None:
        """Point at ``point`` (world ENU) from now on, or at the navigator's target with ``next_waypoint``."""
        self.roi, self.roi_next, self.roi_offsets = point, next_waypoint, offsets

    def clear_roi(self) -> None:
        self.roi, self.roi_next, self.roi_offsets = None, False, (0.0, 0.0)

    def neutral(self) -> None:
        """ROI_NONE: PX4's gimbal goes back to its neutral attitude (horizon, straight ahead)."""
        self.clear_roi()
        self._set_angles(0.0, 0.0, False)

    def aim_at(self, here: tuple[float, float, float], there: tuple[float, float, float],
               offsets: tuple[float, float] = (0.0, 0.0)) -> None:
        """Set the angles that look from ``here`` at ``there`` (world ENU): the pitch down to it and an
        earth-frame yaw (its bearing), as PX4's gimbal computes them for a location. Within 0.5 m
        horizontally it looks straight down and keeps its yaw."""
        dx, dy, dz = there[0] - here[0], there[1] - here[1], there[2] - here[2]
        dist = math.hypot(dx, dy)
        pitch = math.degrees(math.atan2(dz, dist)) if dist > 0.5 else self.PITCH_MIN
        yaw = math.degrees(math.atan2(dx, dy)) + offsets[1] if dist > 0.5 else math.nan
        self._set_angles(pitch + offsets[0], yaw, True)

    def allowed(self, sysid: int, compid: int) -> bool:
        if self.primary == (0, 0):
            return True
        return (sysid, compid) in (self.primary, self.secondary)

    def configure(self, p1: float, p2: float, p3: float, p4: float, sysid: int, compid: int) -> bool:
        """DO_GIMBAL_MANAGER_CONFIGURE: -1 leave, -2 set to the sender, -3 release if the sender holds it."""
        def pick(cur, s, c):
            if not (s == s and c == c):
                return cur
            if s == -1:
                return cur
            if s == -2:
                return (sysid, compid)
            if s == -3:
                return (0, 0) if cur == (sysid, compid) else cur
            if 0 <= s <= 255 and 0 <= c <= 255:
                return (int(s), int(c))
            return None
        prim, sec = pick(self.primary, p1, p2), pick(self.secondary, p3, p4)
        if prim is None or sec is None:
            return False
        self.primary, self.secondary = prim, sec
        return True

    # -- dynamics --------------------------------------------------------------------------------
    def step(self, dt: float, vehicle_yaw_deg: float, position: tuple[float, float, float] | None = None) -> None:
        """Slew towards the targets; with a region of interest and the vehicle's ``position``, aim first."""
        if self.roi is not None and position is not None:
            self.aim_at(position, self.roi, self.roi_offsets)
        old_p, old_y = self.pitch, self.yaw_rel
        if self._pitch_target is not None:
            err = self._pitch_target - self.pitch
            lim = self.pitch_rate_max * dt
            self.pitch += max(-lim, min(lim, err))
        else:
            self.pitch = max(self.PITCH_MIN, min(self.PITCH_MAX, self.pitch + self._pitch_rate * dt))
        if self._yaw_target is not None:
            target_rel = wrap_deg(self._yaw_target - vehicle_yaw_deg) if self.yaw_lock else self._yaw_target
            err = wrap_deg(target_rel - self.yaw_rel)
            lim = self.yaw_rate_max * dt
            self.yaw_rel = wrap_deg(self.yaw_rel + max(-lim, min(lim, err)))
        else:
            self.yaw_rel = wrap_deg(self.yaw_rel + self._yaw_rate * dt)
        self.rate_pitch = (self.pitch - old_p) / dt
        self.rate_yaw = wrap_deg(self.yaw_rel - old_y) / dt

    def device_flags(self) -> int:
        return ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME | (YAW_LOCK if self.yaw_lock else 0)

    def quaternion(self) -> tuple[float, float, float, float]:
        """Attitude quaternion (w, x, y, z): roll 0, pitch, yaw relative to the vehicle (FRD)."""
        p, y = math.radians(self.pitch) * 0.5, math.radians(self.yaw_rel) * 0.5
        cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        return (cp * cy, -sp * sy, sp * cy, cp * sy)
