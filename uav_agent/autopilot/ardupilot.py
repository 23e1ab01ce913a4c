"""ArduPilot Copter flavour: GUIDED mode, NAV_TAKEOFF with the altitude in param7, position targets
with ArduPilot's position-only mask (3576) and yaw by CONDITION_YAW.

What ArduPilot does differently from PX4, and why this link does what it does:
- it streams only what it is asked for (SRx_ parameters or SET_MESSAGE_INTERVAL), so the link asks
  for every message it reads right after connecting, at a real autopilot's rates;
- it refuses to arm for a while after boot ("AHRS: waiting for home", "Need Position Estimate") and,
  armed without a position estimate, it refuses GUIDED and disarms itself: the link waits for a
  finite LOCAL_POSITION_NED (the EKF's estimate) and a 3-D GPS fix before arming, and retries;
- it disarms again if no take-off follows the arming within seconds: take-off is sent at once;
- a position target in GUIDED persists (no stream needed), but the link still re-sends it at 2 Hz of
  the vehicle's clock, because a UDP datagram can be lost and nothing would resend it.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from .link import AutopilotLink, log
from .requests import RESULT_NAMES
from .telemetry import yaw_error_deg
from .types import AutopilotError, AutopilotTimeout, Telemetry

COPTER_GUIDED = 4
COPTER_LAND = 9
TYPE_MASK_POSITION = 3576  # x, y, z used; everything else, yaw included, ignored
TYPE_MASK_POSITION_YAW = 2552  # x, y, z and yaw: ArduPilot 4.x takes it, for autopilots without CONDITION_YAW
RESEND_PERIOD_MS = 500
# message id -> rate (Hz of the vehicle's clock): what this link reads, at a real autopilot's rates.
STREAMS = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: 10.0,
}


class ArduPilotLink(AutopilotLink):
    flavour = "ardupilot"
    SPEED_PARAMS = ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN")  # cm/s

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._target: tuple[float, float, float] | None = None
        self._target_yaw_deg: float | None = None
        self._last_resend_ms = -10**9
        self._yaw_in_target = False  # set once CONDITION_YAW turns out unsupported
        self._yaw_command_ok = False  # set once CONDITION_YAW has been accepted: later ones need no ack
        self._mount_control = False
        self._feed.on_sample.append(self._resend_target)

    def _check_flavour(self) -> None:
        if self.autopilot_type not in (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, -1):
            raise AutopilotError(f"{self.url}: the autopilot is MAV_AUTOPILOT {self.autopilot_type}, "
                                 f"not ArduPilot ({mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}); "
                                 "choose its flavour (--flavour)")

    async def _after_connect(self) -> None:
        refused = []
        for message_id, rate in STREAMS.items():
            try:
                result = await self.set_message_interval(message_id, rate)
            except AutopilotTimeout:
                result = -1
            if result != mavlink.MAV_RESULT_ACCEPTED:
                refused.append(message_id)
        if refused:
            # Older firmware knows only the grouped streams: ask for all of them at once.
            log.info("SET_MESSAGE_INTERVAL refused for %s; asking with REQUEST_DATA_STREAM", refused)
            self.send_message("REQUEST_DATA_STREAM", {"req_stream_id": mavlink.MAV_DATA_STREAM_ALL,
                                                      "req_message_rate": 10, "start_stop": 1})

    def _resend_target(self, sample: Telemetry) -> None:
        if self._target is None or sample.time_boot_ms - self._last_resend_ms < RESEND_PERIOD_MS:
            return
        self._last_resend_ms = sample.time_boot_ms
        self._send_target(sample.time_boot_ms)

    def _send_target(self, stamp_ms: int) -> None:
        n, e, d = self._target
        with_yaw = self._yaw_in_target and self._target_yaw_deg is not None
        self.send_message("SET_POSITION_TARGET_LOCAL_NED", {
            "time_boot_ms": stamp_ms, "coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED,
            "type_mask": TYPE_MASK_POSITION_YAW if with_yaw else TYPE_MASK_POSITION,
            "x": n, "y": e, "z": d, "vx": 0.0, "vy": 0.0, "vz": 0.0, "afx": 0.0, "afy": 0.0, "afz": 0.0,
            "yaw": math.radians(self._target_yaw_deg) if with_yaw else 0.0, "yaw_rate": 0.0})

    async def wait_healthy(self, timeout_s: float = 90.0) -> None:
        def has_estimate() -> bool:
            # GPS_RAW_INT may not be streamed by every setup: when it never came, the EKF's finite
            # local position is the estimate to go by.
            fix = self._feed.gps_fix
            return self.latest() is not None and (fix < 0 or fix >= mavlink.GPS_FIX_TYPE_3D_FIX)

        await self.until_state(has_estimate, timeout_s, "no position estimate (gps fix and local position)")

    async def _try_arm(self) -> str | None:
        # GUIDED first: ArduPilot checks the position estimate for GUIDED at arming, which is the
        # check that matters, instead of arming in STABILIZE and failing later.
        try:
            await self.set_mode(COPTER_GUIDED, timeout_s=5.0)
            return await self._command_arm()
        except AutopilotError as exc:
            return str(exc)

    async def _command_takeoff(self, altitude_m: float) -> None:
        await self.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, altitude_m)

    async def _hover_after_takeoff(self, start: Telemetry, reached: Telemetry, altitude_m: float,
                                   timeout_s: float) -> None:
        self._target = (start.north_m, start.east_m, -altitude_m)
        self._send_target(reached.time_boot_ms)

    async def set_position_ned(self, north_m: float, east_m: float, down_m: float, yaw_deg: float) -> None:
        if self.custom_mode != COPTER_GUIDED:
            raise AutopilotError(f"autopilot {self.sysid}: not in GUIDED (mode {self.custom_mode}); "
                                 "take off first")
        self._target = (float(north_m), float(east_m), float(down_m))
        new_yaw = self._target_yaw_deg is None or yaw_error_deg(yaw_deg, self._target_yaw_deg) > 0.1
        self._target_yaw_deg = float(yaw_deg)
        now = self.latest()
        self._send_target(now.time_boot_ms if now else 0)
        if new_yaw and self._yaw_command_ok:
            self.command_nowait(mavlink.MAV_CMD_CONDITION_YAW, yaw_deg % 360.0, 0.0, 0.0, 0.0)
        elif new_yaw and not self._yaw_in_target:
            # param1 heading (0..360), param2 rate (0: the autopilot's default), param3 direction
            # (0: the shorter way), param4 0: absolute.
            result = await self.command_long(mavlink.MAV_CMD_CONDITION_YAW, yaw_deg % 360.0, 0.0, 0.0, 0.0, check=False)
            self._yaw_command_ok = result == mavlink.MAV_RESULT_ACCEPTED
            if result == mavlink.MAV_RESULT_UNSUPPORTED:  # carry the heading in the position target instead
                log.info("autopilot %d has no CONDITION_YAW: yaw travels in the position target (mask %d)",
                         self.sysid, TYPE_MASK_POSITION_YAW)
                self._yaw_in_target = True
                self._send_target(now.time_boot_ms if now else 0)
            elif result != mavlink.MAV_RESULT_ACCEPTED:
                raise AutopilotError(f"autopilot {self.sysid}: CONDITION_YAW {RESULT_NAMES.get(result, result)}"
                                     + self.recent_status())

    async def set_gimbal(self, tilt_deg: float, wait: bool = True) -> None:
        tilt = max(0.0, min(90.0, float(tilt_deg)))
        mount = (mavlink.MAV_CMD_DO_MOUNT_CONTROL, -tilt, 0.0, 0.0, 0, 0, 0, mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING)
        if self._mount_control:
            if wait:
                await self.command_long(*mount)
            else:
                self.command_nowait(*mount)
            return
        try:
            await super().set_gimbal(tilt_deg, wait)
        except AutopilotError as exc:
            # A servo mount without the gimbal manager: the older mount command does the same.
            log.info("gimbal manager refused (%s); using DO_MOUNT_CONTROL", exc)
            await self.command_long(*mount)
            self._mount_control = True

    async def land(self, timeout_s: float = 120.0) -> None:
        self._target = None
        await self.set_mode(COPTER_LAND)
        await self.wait_until(lambda s: s.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND or not s.armed,
                              timeout_s, "landed")
