"""ArduPilot Copter flavour: GUIDED mode, NAV_TAKEOFF with the altitude in param7, position targets
that carry the heading (mask 2552).

What ArduPilot does differently from PX4, and why this link does what it does:
- it streams only what it is asked for (SRx_ parameters or SET_MESSAGE_INTERVAL), so the link asks
  for every message it reads right after connecting, at a real autopilot's rates, one by one: a
  message refused (FAILED: one it never sends) is left out, and only firmware without
  SET_MESSAGE_INTERVAL gets REQUEST_DATA_STREAM, for the groups of what it did not take;
- it refuses to arm for a while after boot ("AHRS: waiting for home", "Need Position Estimate") and,
  armed without a position estimate, it refuses GUIDED and disarms itself: the link waits for a
  finite LOCAL_POSITION_NED (the EKF's estimate), a 3-D GPS fix and home before arming, and retries;
- Copter SITL has no mount unless MNT1_TYPE says so, and then fails every gimbal command: the link
  reads MNT1_TYPE before arming (``NoGimbal``), never finding out in the air;
- it disarms again if no take-off follows the arming within seconds: take-off is sent at once;
- every position target sets GUIDED's yaw mode: one without a heading puts back the default (face
  the way to the target), undoing a CONDITION_YAW. So the heading travels in every target;
- a position target in GUIDED persists (no stream needed), but the link still re-sends it at 2 Hz of
  the vehicle's clock, because a UDP datagram can be lost and nothing would resend it.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from .link import AutopilotLink, log
from .types import AutopilotError, AutopilotTimeout, NoGimbal, Telemetry

COPTER_GUIDED = 4
COPTER_LAND = 9
TYPE_MASK_POSITION_YAW = 2552  # x, y, z and yaw used; velocity, acceleration and yaw rate ignored
RESEND_PERIOD_MS = 500
# message id -> rate (Hz of the vehicle's clock): what this link reads, at a real autopilot's rates.
# Not OBSTACLE_DISTANCE: ArduPilot takes it in and never sends it; its proximity sectors come out as
# DISTANCE_SENSOR.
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
}
# ArduPilot's REQUEST_DATA_STREAM group of each, for firmware without SET_MESSAGE_INTERVAL.
STREAM_GROUPS = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: mavlink.MAV_DATA_STREAM_EXTRA1,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: mavlink.MAV_DATA_STREAM_POSITION,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: mavlink.MAV_DATA_STREAM_POSITION,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: mavlink.MAV_DATA_STREAM_EXTRA3,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: mavlink.MAV_DATA_STREAM_EXTRA3,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: mavlink.MAV_DATA_STREAM_EXTRA3,
    mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: mavlink.MAV_DATA_STREAM_EXTRA3,
}
MOUNT_TYPE_PARAM = "MNT1_TYPE"   # ArduPilot 4.3 and later; 0 = no mount


class ArduPilotLink(AutopilotLink):
    flavour = "ardupilot"
    SPEED_PARAMS = ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN")  # cm/s

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._target: tuple[float, float, float, float] | None = None   # n, e, d (m), yaw (rad)
        self._last_resend_ms = -10**9
        self._mount_control = False
        self._feed.on_sample.append(self._resend_target)

    def _check_flavour(self) -> None:
        if self.autopilot_type not in (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, -1):
            raise AutopilotError(f"{self.url}: the autopilot is MAV_AUTOPILOT {self.autopilot_type}, "
                                 f"not ArduPilot ({mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}); "
                                 "choose its flavour (--flavour)")

    async def _after_connect(self) -> None:
        unknown: dict[int, float] = {}   # group -> rate, for what SET_MESSAGE_INTERVAL could not ask
        for message_id, rate in STREAMS.items():
            try:
                result = await self.set_message_interval(message_id, rate)
            except AutopilotTimeout:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            if result == mavlink.MAV_RESULT_UNSUPPORTED:
                group = STREAM_GROUPS[message_id]
                unknown[group] = max(rate, unknown.get(group, 0.0))
            elif result != mavlink.MAV_RESULT_ACCEPTED:
                # This autopilot does not send it: the others keep the rates they were given.
                log.info("autopilot %d does not stream message %d (SET_MESSAGE_INTERVAL %d); going without it",
                         self.sysid, message_id, result)
        for group, rate in unknown.items():
            # Older firmware without SET_MESSAGE_INTERVAL: the group of each message it did not take,
            # not every group (MAV_DATA_STREAM_ALL would reset the rates already set).
            log.info("autopilot %d: SET_MESSAGE_INTERVAL unsupported; asking data stream %d at %g Hz",
                     self.sysid, group, rate)
            self.send_message("REQUEST_DATA_STREAM", {"req_stream_id": group, "req_message_rate": int(math.ceil(rate)),
                                                      "start_stop": 1})

    def _resend_target(self, sample: Telemetry) -> None:
        if self._target is None or sample.time_boot_ms - self._last_resend_ms < RESEND_PERIOD_MS:
            return
        self._last_resend_ms = sample.time_boot_ms
        self._send_target(sample.time_boot_ms)

    def _send_target(self, stamp_ms: int) -> None:
        n, e, d, yaw = self._target
        self.send_message("SET_POSITION_TARGET_LOCAL_NED", {
            "time_boot_ms": stamp_ms, "coordinate_frame": mavlink.MAV_FRAME_LOCAL_NED,
            "type_mask": TYPE_MASK_POSITION_YAW, "x": n, "y": e, "z": d, "vx": 0.0, "vy": 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": yaw, "yaw_rate": 0.0})

    async def _wait_estimate(self, timeout_s: float) -> None:
        def has_estimate() -> bool:
            # GPS_RAW_INT may not be streamed by every setup: when it never came, the EKF's finite
            # local position is the estimate to go by. Home too: the agent places itself by it.
            fix = self._feed.gps_fix
            return (self.latest() is not None and (fix < 0 or fix >= mavlink.GPS_FIX_TYPE_3D_FIX)
                    and self.home is not None)

        await self.until_state(has_estimate, timeout_s, "no position estimate (gps fix, local position and home)")

    async def _check_gimbal(self) -> None:
        try:
            mount_type = await self.get_param(MOUNT_TYPE_PARAM)
        except AutopilotTimeout:       # firmware before 4.3 (MNT_TYPE): look for the gimbal's messages
            await super()._check_gimbal()
            return
        if int(mount_type) == 0:
            raise NoGimbal(f"autopilot {self.sysid} has no gimbal: {MOUNT_TYPE_PARAM} is 0 (no mount configured; "
                           "Copter SITL's default); set it to the mount's type and reboot the autopilot")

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
        yaw = reached.yaw_deg if math.isfinite(reached.yaw_deg) else 0.0
        self._target = (start.north_m, start.east_m, -altitude_m, math.radians(yaw))
        self._send_target(reached.time_boot_ms)

    async def set_position_ned(self, north_m: float, east_m: float, down_m: float, yaw_deg: float) -> None:
        if self.custom_mode != COPTER_GUIDED:
            raise AutopilotError(f"autopilot {self.sysid}: not in GUIDED (mode {self.custom_mode}); "
                                 "take off first")
        # The heading in the target, never CONDITION_YAW: ArduCopter 4.x resets its yaw mode with every
        # target, and the re-sent position-only one undid CONDITION_YAW within 0.5 s (issue 21).
        self._target = (float(north_m), float(east_m), float(down_m), math.radians(yaw_deg))
        now = self.latest()
        self._send_target(now.time_boot_ms if now else 0)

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
