"""MAV_CMD handling, as PX4's commander and navigator take a vehicle_command: COMMAND_LONG and
COMMAND_INT both go through one table from the command id to its handler, and the result goes back
in a COMMAND_ACK to the sender; the SET_MODE message too.

A handler gets the message, its seven parameters (COMMAND_INT's x/y as degrees in a global frame,
NaN where both are 0) and the COMMAND_INT's frame (MAV_FRAME_GLOBAL for a COMMAND_LONG), and
returns a MAV_RESULT, or None where it has sent its own ack.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..control import Setpoint
from . import flavour as F
from . import frames
from . import mission as M
from . import navigator as N
from .commander import (ACCEPTED, CRITICAL, DENIED, ERROR, FAILED, INFO, TEMPORARILY_REJECTED, UNSUPPORTED,
                        WARNING)
from .gimbal_protocol import is_our_gimbal
from .roi import apply_roi
from .streams import MAX_STREAM_HZ, ON_REQUEST_ONLY

NAN = math.nan
FORCE_MAGIC = 21196     # COMPONENT_ARM_DISARM param2: arm or disarm whatever the checks say (PX4, ArduPilot)


MOUNT_COMMANDS = frozenset((mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                            mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_MOUNT_CONFIGURE,
                            *N.ROI_COMMANDS))


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


def _any_inf(p) -> bool:
    return any(isinstance(x, float) and math.isinf(x) for x in p)


def _latlon_ok(lat, lon) -> bool:
    return -90 <= lat <= 90 and -180 <= lon <= 180


class Commands:
    def __init__(self, ep):
        self.ep = ep
        self.v = ep.v
        self.mav = ep.mav
        self.table = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._return_to_launch,
            mavlink.MAV_CMD_NAV_LOITER_UNLIM: self._loiter_unlim,
            mavlink.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_DO_ORBIT: self._orbit,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            mavlink.MAV_CMD_DO_SET_HOME: self._set_home,
            mavlink.MAV_CMD_MISSION_START: self._mission_start,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            mavlink.MAV_CMD_DO_PAUSE_CONTINUE: self._pause_continue,
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: self._flight_termination,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_autopilot_capabilities,
            mavlink.MAV_CMD_CONDITION_YAW: self._condition_yaw,
            mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: self._gimbal_pitchyaw,
            mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: self._gimbal_configure,
            mavlink.MAV_CMD_DO_MOUNT_CONTROL: self._mount_control,
            mavlink.MAV_CMD_DO_MOUNT_CONFIGURE: self._mount_configure,
            mavlink.MAV_CMD_DO_SET_ROI_LOCATION: self._roi,
            mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET: self._roi,
            mavlink.MAV_CMD_DO_SET_ROI_NONE: self._roi,
            mavlink.MAV_CMD_DO_SET_ROI: self._roi,
            mavlink.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            mavlink.MAV_CMD_PREFLIGHT_CALIBRATION: self._calibration,
            mavlink.MAV_CMD_DO_START_MAG_CAL: self._calibration,
            mavlink.MAV_CMD_PREFLIGHT_UAVCAN: self._calibration,
        }

    def handlers(self) -> dict:
        return {"COMMAND_LONG": self._on_command_long, "COMMAND_INT": self._on_command_int,
                "SET_MODE": self._on_set_mode, "SERIAL_CONTROL": self._on_serial_control}

    # -- what a simulated airframe has not got ---------------------------------------------------------
    def _calibration(self, m, p, frame):
        """Its sensors are exact: nothing to calibrate. Said at once, so a ground station does not wait
        out the calibration's time-out."""
        self.v.statustext(WARNING, "Calibration not supported: simulated sensors need none")
        return UNSUPPORTED

    def _on_serial_control(self, m) -> None:
        """The MAVLink shell (MAVProxy's and QGroundControl's console): there is no NuttX shell here, so
        answer on the same device with one line that says so, rather than leave the console waiting."""
        if m.device != mavlink.SERIAL_CONTROL_DEV_SHELL or not m.flags & mavlink.SERIAL_CONTROL_FLAG_RESPOND:
            return
        line = b"nsh: not available: flight_sim has no shell (MAV_RESULT_UNSUPPORTED)\n"
        self.mav.serial_control_send(device=mavlink.SERIAL_CONTROL_DEV_SHELL, flags=mavlink.SERIAL_CONTROL_FLAG_REPLY,
                                     timeout=0, baudrate=0, count=len(line), data=list(line.ljust(70, b"\0")))

    def _inject_failure(self, m, p, frame):
        """MAV_CMD_INJECT_FAILURE: param1 the FAILURE_UNIT, param2 the FAILURE_TYPE, param3 the instance."""
        if not _finite(p[0], p[1], p[2]):
            return DENIED
        result = self.v.failures.inject(int(p[0]), int(p[1]), int(p[2]))
        self._ack(m, mavlink.MAV_CMD_INJECT_FAILURE, result)
        self.v.failures.settle()      # a MAVLink signal loss starts after its ack
        return None

    # -- the wire --------------------------------------------------------------------------------
    def _ack(self, m, command: int, result: int) -> None:
        self.mav.command_ack_send(command=command, result=result, progress=0, result_param2=0,
                                  target_system=m.get_srcSystem(), target_component=m.get_srcComponent())

    def _on_command_long(self, m) -> None:
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        self._run(m, m.command, p, mavlink.MAV_FRAME_GLOBAL)

    def _on_command_int(self, m) -> None:
        p = [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z]
        if m.frame in frames.GLOBAL:    # x/y are degE7 for global frames
            p[4] = m.x / 1e7 if m.x != 0 or m.y != 0 else NAN
            p[5] = m.y / 1e7 if m.x != 0 or m.y != 0 else NAN
        self._run(m, m.command, p, m.frame)

    def _run(self, m, cmd: int, p: list, frame: int) -> None:
        fn = self.table.get(cmd)
        if fn is None:
            self._ack(m, cmd, UNSUPPORTED)
            return
        if cmd in MOUNT_COMMANDS and not self.v.has_mount:
            # ArduPilot without a mount configured (MNT1_TYPE 0) has no backend to hand them to.
            self._ack(m, cmd, FAILED)
            return
        result = fn(m, p, frame)
        if result is not None:
            self._ack(m, cmd, result)

    def _on_set_mode(self, m) -> None:
        v = self.v
        if m.target_system != self.ep.sysid:
            return
        if v.flavour.name == "px4":
            custom = m.custom_mode
            mode = v.flavour.mode_from_custom(custom)
            custom_enabled = m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            res = DENIED if mode is None or not custom_enabled else v.commander.set_mode(mode, v.t)
            self._ack(m, mavlink.MAV_CMD_DO_SET_MODE, res)
        else:
            res = self._set_mode(m.base_mode | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, m.custom_mode, 0)
            self._ack(m, mavlink.MAVLINK_MSG_ID_SET_MODE, res)   # ArduPilot acks SET_MODE with its message id

    def _set_mode(self, base: int, main: int, sub: int) -> int:
        v = self.v
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        if v.flavour.name == "px4":
            if not (0 <= main <= 255 and 0 <= sub <= 255):
                return DENIED
            custom = (main << 16) | (sub << 24)
        else:
            custom = main
        mode = v.flavour.mode_from_custom(custom)
        if mode is None:
            return DENIED
        return v.commander.set_mode(mode, v.t)

    # -- arming and modes ------------------------------------------------------------------------
    def _arm_disarm(self, m, p, frame):
        c, t = self.v.commander, self.v.t
        force = _finite(p[1]) and int(p[1]) == FORCE_MAGIC
        if not _finite(p[0]):
            return DENIED
        if p[0] > 0.5:
            return c.arm(t, force)
        return c.disarm(t, force)

    def _takeoff(self, m, p, frame):
        v, c, t = self.v, self.v.commander, self.v.t
        if c.crashed:
            return DENIED
        if v.flavour.name == "ardupilot":
            if not c.armed or c.mode != F.GUIDED:
                v.statustext(WARNING, "Takeoff: must be armed and in GUIDED")
                return FAILED
            if not c.landed:
                return FAILED
            alt = p[6] if _finite(p[6]) and p[6] > 0 else 2.5
            v._guided_takeoff_alt = min(alt, v.fence_hi[2])
            v.navigator.guided_takeoff(v._guided_takeoff_alt)
            return ACCEPTED
        if not c.gps_ok:
            return TEMPORARILY_REJECTED
        # PX4 reads param7 as an AMSL altitude and never takes off lower than MIS_TAKEOFF_ALT above home,
        # saying so (navigator's takeoff.cpp): info without an altitude, critical for one below it
        # (MAVProxy's `takeoff 30` sends 30 m AMSL). The climb stays inside the fence.
        minimum = v.params.get("MIS_TAKEOFF_ALT", 2.5)
        severity = INFO
        if _finite(p[6]):
            rel = p[6] - (v.geo.alt0_m + v.home[2])
            severity = None if rel >= minimum - 0.1 else CRITICAL
            if rel >= minimum:
                v.takeoff_override_m = min(rel, v.fence_hi[2] - v.home[2] - 1.0)
        res = c.set_mode(F.TAKEOFF, t)
        if res == ACCEPTED and severity is not None:
            v.statustext(severity, f"Using minimum takeoff altitude: {minimum:.2f} m")
        return res

    def _land(self, m, p, frame):
        return self.v.commander.set_mode(F.LAND, self.v.t)

    def _return_to_launch(self, m, p, frame):
        return self.v.commander.set_mode(F.RTL, self.v.t)

    def _loiter_unlim(self, m, p, frame):
        return self.v.commander.set_mode(F.HOLD, self.v.t)

    def _do_set_mode(self, m, p, frame):
        if not _finite(p[0], p[1]):
            return DENIED
        return self._set_mode(int(p[0]), int(p[1]), int(p[2]) if _finite(p[2]) else 0)

    def _pause_continue(self, m, p, frame):
        v = self.v
        if not _finite(p[0]):
            return DENIED
        return v.commander.set_mode(F.MISSION if p[0] > 0.5 else F.HOLD, v.t)

    def _flight_termination(self, m, p, frame):
        if not _finite(p[0]):
            return DENIED
        if p[0] > 0.5:
            self.v.commander.terminate(self.v.t)
        return ACCEPTED

    # -- where to fly ----------------------------------------------------------------------------
    def _reposition(self, m, p, frame):
        v, c = self.v, self.v.commander
        if not c.armed:
            v.statustext(WARNING, "Reposition rejected: vehicle not armed")
            return TEMPORARILY_REJECTED
        if _any_inf(p):
            return DENIED
        x, y, z = v.position()
        if _finite(p[4], p[5]):
            if not _latlon_ok(p[4], p[5]):
                return DENIED
            x, y, _ = v.geo.to_local(p[4], p[5], 0.0)
        if _finite(p[6]):
            z = v.home[2] + p[6] if frame in frames.RELATIVE_ALT else p[6] - v.geo.alt0_m
        if not v.inside_fence(x, y, z):
            v.statustext(ERROR, "Reposition rejected: target outside geofence")
            return DENIED
        if v.flavour.name == "px4":
            # PX4 takes param4 as the heading in radians (navigator: rep->current.yaw = param4), and so
            # MAVSDK's goto_location sends it; the message set's "deg" is not what PX4 does.
            yaw = p[3] if _finite(p[3]) else NAN
            res = c.set_mode(F.HOLD, v.t) if c.mode != F.HOLD else ACCEPTED
            if res != ACCEPTED:
                return res
            v.navigator.reposition(x, y, z, yaw, p[0] if _finite(p[0]) else NAN)
        else:
            # ArduPilot Copter: outside GUIDED only with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (param2),
            # the switch to GUIDED (FAILED if that is refused; entering GUIDED starts from the stopping
            # point), then the destination, which carries no heading (param4 unused).
            change_mode = _finite(p[1]) and int(p[1]) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            if c.mode != F.GUIDED and not change_mode:
                return DENIED
            x, y, z = v.fence_clamp(x, y, z)
            if c.mode != F.GUIDED and c.set_mode(F.GUIDED, v.t) != ACCEPTED:
                return FAILED
            v.navigator.set_offboard(Setpoint(n=y, e=x, d=-z, yaw=NAN))
        return ACCEPTED

    def _orbit(self, m, p, frame):     # PX4's; ArduPilot Copter has no such command
        v, c, nav = self.v, self.v.commander, self.v.navigator
        if v.flavour.name != "px4":
            return UNSUPPORTED
        if _any_inf(p):
            return DENIED
        orbiting = c.mode == F.ORBIT
        # NaN: PX4's defaults, or what the orbit under way has (the MAVLink rule for each parameter).
        radius = p[0] if _finite(p[0]) else nav.orbit_radius if orbiting else N.ORBIT_RADIUS_MIN_M
        if not N.ORBIT_RADIUS_MIN_M <= abs(radius) <= N.ORBIT_RADIUS_MAX_M:
            v.statustext(ERROR, "Orbit rejected: radius out of range")
            return DENIED
        speed = p[1] if _finite(p[1]) else nav.orbit_speed if orbiting else N.ORBIT_DEFAULT_SPEED
        yaw_mode = int(p[2]) if _finite(p[2]) and 0 <= p[2] <= N.ORBIT_YAW_RC_CONTROLLED else N.ORBIT_YAW_TO_CENTER
        x, y, z = v.position()
        if orbiting:
            (x, y), z = nav.orbit_center, nav.orbit_z
        if _finite(p[4], p[5]):
            if not _latlon_ok(p[4], p[5]):
                return DENIED
            x, y, _ = v.geo.to_local(p[4], p[5], 0.0)
        if _finite(p[6]):
            # AMSL whatever the frame, as PX4's orbit reads it (MAVSDK's do_orbit sends an AMSL altitude
            # in a COMMAND_INT framed GLOBAL_RELATIVE_ALT).
            z = p[6] - v.geo.alt0_m
        if not v.inside_fence(x, y, z):
            v.statustext(ERROR, "Orbit rejected: centre outside geofence")
            return DENIED
        if c.landed or not c.armed:
            v.statustext(WARNING, "Orbit rejected: not in the air")
            return TEMPORARILY_REJECTED
        nav.set_orbit(radius, speed, yaw_mode, (x, y), z)
        return ACCEPTED if orbiting else c.set_mode(F.ORBIT, v.t)

    def _change_speed(self, m, p, frame):
        if not _finite(p[1]):
            return DENIED
        self.v.navigator.speed = p[1] if p[1] > 0 else NAN
        return ACCEPTED

    def _set_home(self, m, p, frame):
        v = self.v
        if _finite(p[0]) and p[0] > 0.5:
            x, y, z = v.position()
            v.home = (x, y, z - v.qp.gear_height_m)
        elif _finite(p[4], p[5], p[6]) and _latlon_ok(p[4], p[5]):
            home = v.geo.to_local(p[4], p[5], p[6])
            # A home the vehicle could never return to (or whose numbers overflow MAVLink's fields).
            if not (math.hypot(home[0], home[1]) < 100e3 and -1000.0 < home[2] < 10e3):
                return DENIED
            v.home = home
        else:
            return DENIED
        self.ep.telemetry.send_home()
        return ACCEPTED

    # -- the mission -----------------------------------------------------------------------------
    def _mission_start(self, m, p, frame):
        v = self.v
        if _finite(p[0]) and 0 <= p[0] < len(v.mission.items(M.MISSION)):
            v.mission.current = int(p[0])
            v.mission.version += 1
        return v.commander.set_mode(F.MISSION, v.t)

    def _set_mission_current(self, m, p, frame):
        v = self.v
        if not _finite(p[0]) or not 0 <= p[0] < max(1, len(v.mission.items(M.MISSION))):
            return DENIED
        self.ep.mission_protocol.make_current(int(p[0]))
        self.ep.telemetry.send_mission_current()
        return ACCEPTED

    # -- streams ---------------------------------------------------------------------------------
    def _set_message_interval(self, m, p, frame):
        if not _finite(p[0], p[1]):
            return DENIED
        ep = self.ep
        mid, us = int(p[0]), p[1]
        if mid in self.v.flavour.never_sends:
            # ArduPilot answers FAILED for a message it has no sender for (one it only receives,
            # as OBSTACLE_DISTANCE), and changes no stream.
            return FAILED
        if mid not in ep.telemetry.senders or mid in ON_REQUEST_ONLY:
            return UNSUPPORTED
        link = ep.rx_link
        if us == -1:
            ep.set_rate(mid, 0.0, link)
        elif us == 0:
            ep.set_rate(mid, ep.default_hz(mid), link)
        elif us > 0:
            ep.set_rate(mid, min(MAX_STREAM_HZ, 1e6 / us), link)
        else:
            return DENIED
        return ACCEPTED

    def _get_message_interval(self, m, p, frame):
        if not _finite(p[0]) or not 0 <= p[0] <= 65535:
            return DENIED
        ep = self.ep
        mid = int(p[0])
        st = ep.link_streams[ep.rx_link or 0].get(mid)
        us = int(st[0] * 1e6) if st else (-1 if mid in ep.telemetry.senders else 0)
        self.mav.message_interval_send(message_id=mid & 0xFFFF, interval_us=us)
        return ACCEPTED

    def _request_message(self, m, p, frame):
        if not _finite(p[0]):
            return DENIED
        if int(p[0]) in self.v.flavour.never_sends:
            return FAILED
        fn = self.ep.telemetry.senders.get(int(p[0]))
        if fn is None:
            return UNSUPPORTED
        self._ack(m, mavlink.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)   # the ack first, then the message
        fn()
        return None

    def _request_autopilot_capabilities(self, m, p, frame):
        self._ack(m, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, ACCEPTED)
        self.ep.telemetry.send_autopilot_version()
        return None

    # -- heading ---------------------------------------------------------------------------------
    def _condition_yaw(self, m, p, frame):
        """ArduCopter's CONDITION_YAW: param1 the heading (0..360 deg, or an offset with param4 = 1),
        param2 the rate (deg/s, 0: the default), param3 the direction of an offset (-1 ccw, else cw).
        It sets a fixed heading that the next target without a yaw undoes (navigator.guided_yaw)."""
        v = self.v
        if v.flavour.name != "ardupilot":
            return UNSUPPORTED       # PX4 takes the heading in the setpoint, not as a command
        if not _finite(p[0], p[3]) or not 0.0 <= p[0] <= 360.0 or p[3] not in (0.0, 1.0):
            return FAILED
        rate = math.radians(p[1]) if _finite(p[1]) and p[1] > 0 else NAN
        if p[3] == 1.0:
            sign = -1.0 if _finite(p[2]) and p[2] < 0 else 1.0
            heading = v.body.state.yaw + sign * math.radians(p[0])
        else:
            heading = math.radians(p[0])
        v.navigator.fix_guided_yaw(heading, rate)
        return ACCEPTED

    # -- the gimbal ------------------------------------------------------------------------------
    def _gimbal_pitchyaw(self, m, p, frame):
        g = self.v.gimbal
        dev = p[6]
        if _finite(dev) and not is_our_gimbal(int(dev)):
            return DENIED
        if not g.allowed(m.get_srcSystem(), m.get_srcComponent()):
            return DENIED
        flags = int(p[4]) if _finite(p[4]) else 0
        lock = bool(flags & mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK)
        if not (_finite(p[0]) or _finite(p[1])) and (_finite(p[2]) or _finite(p[3])):
            ok = g.command_rates(p[2], p[3])
        else:
            ok = g.command_angles(p[0], p[1], lock)
        return ACCEPTED if ok else DENIED

    def _gimbal_configure(self, m, p, frame):
        g = self.v.gimbal
        dev = p[6]
        if _finite(dev) and not is_our_gimbal(int(dev)):
            return DENIED
        ok = g.configure(p[0], p[1], p[2], p[3], m.get_srcSystem(), m.get_srcComponent())
        if ok:
            self.ep.telemetry.send_gimbal_manager_status()
        return ACCEPTED if ok else DENIED

    def _mount_control(self, m, p, frame):     # pitch deg, roll deg, yaw deg
        ok = self.v.gimbal.command_angles(p[0], p[2], False)
        return ACCEPTED if ok else DENIED

    def _mount_configure(self, m, p, frame):
        return ACCEPTED

    def _roi(self, m, p, frame):
        return apply_roi(self.v, m.command, p, frame)
