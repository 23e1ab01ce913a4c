"""The vehicle's MAVLink endpoint: heartbeat and telemetry streams, commands and acks, parameters,
the mission protocol, gimbal manager v2, distance sensors, and the .tlog of everything on the wire.

Every MAVLink time field comes from the simulation clock (``vehicle.t``); stream rates are per
simulated second. Link-side timeouts (mission transfer retries) run on the wall clock.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..control import Setpoint
from ..control.mathutil import euler_from_quat, ned_to_body, quat_from_euler
from ..sensors.lidar import SCAN_STEP_DEG
from . import flavour as F
from . import mission as M
from . import navigator as N
from .commander import ACCEPTED, DENIED, FAILED, TEMPORARILY_REJECTED, UNSUPPORTED
from .links import Tlog, UdpLink
from .packing import FastPacking

log = logging.getLogger("flight_sim")

NAN = math.nan
AUTOPILOT_COMPID = 1
GIMBAL_DEVICE_ID = 1          # a non-MAVLink gimbal device (1..6) attached to the autopilot's manager
UINT16_MAX = 65535
INT16_MAX = 32767

# MAVLink message ids used as stream keys
HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE, ATTITUDE_QUATERNION = 0, 1, 2, 24, 30, 31
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, MISSION_CURRENT, VFR_HUD, BATTERY_STATUS = 32, 33, 42, 74, 147
AUTOPILOT_VERSION, DISTANCE_SENSOR, HOME_POSITION, EXTENDED_SYS_STATE, OBSTACLE_DISTANCE = 148, 132, 242, 245, 330
GPS_GLOBAL_ORIGIN, ALTITUDE = 49, 141
GIMBAL_MANAGER_INFORMATION, GIMBAL_MANAGER_STATUS = 280, 281
GIMBAL_DEVICE_INFORMATION, GIMBAL_DEVICE_ATTITUDE_STATUS = 283, 285
SCALED_PRESSURE, HIGHRES_IMU, ODOMETRY, ORBIT_EXECUTION_STATUS = 29, 105, 331, 360

PX4_RATES = {HEARTBEAT: 1.0, SYS_STATUS: 2.0, EXTENDED_SYS_STATE: 2.0, GLOBAL_POSITION_INT: 10.0,
             LOCAL_POSITION_NED: 10.0, ATTITUDE: 20.0, ATTITUDE_QUATERNION: 10.0, VFR_HUD: 4.0,
             BATTERY_STATUS: 1.0, GPS_RAW_INT: 5.0, SYSTEM_TIME: 1.0, HOME_POSITION: 0.5, ALTITUDE: 2.0,
             GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0, GIMBAL_MANAGER_STATUS: 1.0, MISSION_CURRENT: 1.0,
             DISTANCE_SENSOR: -1.0, OBSTACLE_DISTANCE: -1.0,        # -1: at the LiDAR rate
             # PX4's onboard link streams these faster (ODOMETRY 30, HIGHRES_IMU 50 Hz); like ATTITUDE
             # (100 there) they run slower here, for the simulation's speed: SET_MESSAGE_INTERVAL raises them.
             ODOMETRY: 10.0, HIGHRES_IMU: 10.0, SCALED_PRESSURE: 1.0,
             ORBIT_EXECUTION_STATUS: 5.0}                           # while orbiting only, as PX4
# ArduPilot streams only what SRx_ / REQUEST_DATA_STREAM / SET_MESSAGE_INTERVAL ask for.
ARDUPILOT_RATES = {k: (1.0 if k == HEARTBEAT else 0.0) for k in PX4_RATES}
# MAV_DATA_STREAM groups -> messages (ArduPilot's grouping)
DATA_STREAM_GROUPS = {
    1: (GPS_RAW_INT, SCALED_PRESSURE), 2: (SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT), 6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),
    10: (ATTITUDE, ATTITUDE_QUATERNION), 11: (VFR_HUD,),
    12: (BATTERY_STATUS, SYSTEM_TIME, DISTANCE_SENSOR, EXTENDED_SYS_STATE, GIMBAL_DEVICE_ATTITUDE_STATUS,
         HOME_POSITION, OBSTACLE_DISTANCE),
}

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS |
           mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY |
           mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
GIMBAL_CAPS = 32 | 64 | 128 | 256 | 512 | 1024 | 4096   # pitch/yaw axis, follow, lock; yaw in earth frame


# The geomagnetic field at the world's origin (47.4 N, 8.55 E): 0.48 gauss, inclination 63 deg,
# declination 3 deg east (WMM, rounded), NED.
EARTH_FIELD_NED_GAUSS = (0.2176, 0.0114, 0.4277)


def _baro(amsl_m: float) -> tuple[float, float, float]:
    """(pressure hPa, temperature degC, pressure altitude m) of the ISA atmosphere at ``amsl_m``."""
    press = 1013.25 * (1.0 - 2.25577e-5 * amsl_m) ** 5.25588
    return press, 15.0 - 0.0065 * amsl_m, amsl_m


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


class _Wire:
    """File-like sink for pymavlink: each packed packet goes to every link and to the tlog."""

    def __init__(self, ep: "MavlinkEndpoint"):
        self.ep = ep

    def write(self, buf: bytes) -> None:
        self.ep._write(buf)


class MavlinkEndpoint:
    def __init__(self, vehicle, links: list[UdpLink], tlog: Tlog | None = None, epoch_unix: float | None = None,
                 uid_salt: int = 0):
        self.v = vehicle
        vehicle.endpoint = self
        self.links = links
        self.tlog = tlog
        self.epoch_unix = time.time() if epoch_unix is None else epoch_unix
        self.sysid = vehicle.sysid
        # pymavlink's, with the streams' messages packed from its tables (packing.py: the same bytes).
        self.mav = FastPacking(mavlink.MAVLink(_Wire(self), srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPID))
        self.parsers = []
        for _ in links:
            p = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPID)
            p.robust_parsing = True
            self.parsers.append(p)
        self.uid = ((0xD3A2C << 20) ^ (uid_salt & 0xFFFFF)) << 8 | (self.sysid & 0xFF)
        base = PX4_RATES if vehicle.flavour.name == "px4" else ARDUPILOT_RATES
        self.default_rates = dict(base)
        # One stream table per link, as PX4 keeps one per MAVLink instance: SET_MESSAGE_INTERVAL and
        # REQUEST_DATA_STREAM change the streams of the link they came in on, so a companion computer
        # can stop what it does not use without a ground station losing it.
        # (one table also without links: the streams then still go to the tlog)
        self.link_streams: list[dict[int, list]] = [{} for _ in range(max(1, len(links)))]
        self._rx_link: int | None = None       # the link whose input is being handled
        # The links the stream message being packed goes to (None: all). Per thread: the keepalive
        # thread's heartbeat, sent meanwhile, goes to every link.
        self._sending = threading.local()
        lidar_hz = vehicle.config.sensing.lidar_rate_hz
        self._lidar_hz = lidar_hz
        for mid, hz in base.items():
            self._set_rate(mid, lidar_hz if hz < 0 else hz)
        self._senders = {
            HEARTBEAT: self.send_heartbeat, SYS_STATUS: self.send_sys_status, SYSTEM_TIME: self.send_system_time,
            GPS_RAW_INT: self.send_gps_raw, ATTITUDE: self.send_attitude, ATTITUDE_QUATERNION: self.send_attitude_q,
            LOCAL_POSITION_NED: self.send_local_position, GLOBAL_POSITION_INT: self.send_global_position,
            MISSION_CURRENT: self.send_mission_current, VFR_HUD: self.send_vfr_hud,
            BATTERY_STATUS: self.send_battery, HOME_POSITION: self.send_home,
            EXTENDED_SYS_STATE: self.send_extended_sys_state, DISTANCE_SENSOR: self.send_distance_sensors,
            OBSTACLE_DISTANCE: self.send_obstacle_distance, GIMBAL_MANAGER_STATUS: self.send_gimbal_manager_status,
            GIMBAL_DEVICE_ATTITUDE_STATUS: self.send_gimbal_attitude, AUTOPILOT_VERSION: self.send_autopilot_version,
            GIMBAL_MANAGER_INFORMATION: self.send_gimbal_manager_info,
            GIMBAL_DEVICE_INFORMATION: self.send_gimbal_device_info, GPS_GLOBAL_ORIGIN: self.send_gps_origin,
            ALTITUDE: self.send_altitude, ODOMETRY: self.send_odometry, HIGHRES_IMU: self.send_highres_imu,
            SCALED_PRESSURE: self.send_scaled_pressure, ORBIT_EXECUTION_STATUS: self.send_orbit_status,
        }
        self._param_queue: list[int] = []
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat, "COMMAND_LONG": self._on_command_long, "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode, "SET_POSITION_TARGET_LOCAL_NED": self._on_sp_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_sp_global, "SET_ATTITUDE_TARGET": self._on_sp_attitude,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read, "PARAM_SET": self._on_param_set,
            "MISSION_COUNT": self._on_mission_count, "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item, "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request, "MISSION_REQUEST": self._on_mission_request,
            "MISSION_ACK": self._on_mission_ack, "MISSION_CLEAR_ALL": self._on_mission_clear,
            "MISSION_SET_CURRENT": self._on_mission_set_current, "PING": self._on_ping, "TIMESYNC": self._on_timesync,
            "MANUAL_CONTROL": self._on_manual_control,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "GIMBAL_MANAGER_SET_ATTITUDE": self._on_gimbal_set_attitude,
            "GIMBAL_MANAGER_SET_PITCHYAW": self._on_gimbal_set_pitchyaw,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        self.rx_messages = 0
        self.rx_errors = 0
        self.tx_errors = 0
        self._last_hb_wall = time.monotonic()
        self._last_reject_text = 0.0
        self._wlock = threading.Lock()
        self._holding = False
        self.applied_seq = 0     # packets applied from the companion, as the sender counts them
        self._seq_unwrapped: dict[tuple[int, int], int] = {}
        self.gcs_heartbeat_wall = 0.0
        self._last_flush = time.monotonic()
        self._last_hb_fields: dict | None = None   # what the last streamed HEARTBEAT said (keepalive repeats it)

    # -- plumbing --------------------------------------------------------------------------------
    def _write(self, buf: bytes) -> None:
        # The keepalive thread may send a heartbeat while the step loop sends: keep each packet's
        # tlog stamp and bytes together, and its place in the queue.
        with self._wlock:
            targets = getattr(self._sending, "targets", None)
            links = self.links if targets is None else [self.links[i] for i in targets]
            if self._holding:
                for link in links:
                    link.queue(buf)
            else:
                for link in links:
                    link.send(buf)
            if self.tlog is not None:
                self.tlog.write(self.unix_usec(), buf)

    def hold(self) -> None:
        """Queue outgoing packets until ``flush``, which sends them in order, several to a datagram."""
        self._holding = True

    def flush(self) -> None:
        with self._wlock:
            self._holding = False
            for link in self.links:
                link.flush()

    def unix_usec(self) -> int:
        return int((self.epoch_unix + self.v.t) * 1e6)

    def boot_ms(self) -> int:
        return int(self.v.t * 1000.0) & 0xFFFFFFFF

    @property
    def streams(self) -> dict[int, list]:
        """The API link's streams: message id -> [interval s, next due s]."""
        return self.link_streams[0]

    def _set_rate(self, mid: int, hz: float, link: int | None = None) -> None:
        """Stream ``mid`` at ``hz`` (0: off) on ``link`` (None: every link)."""
        for i, table in enumerate(self.link_streams):
            if link is not None and i != link:
                continue
            if hz > 0:
                # Slower than one message in 1000 s is as good as off, and keeps intervals in int32 µs.
                table[mid] = [1.0 / max(hz, 1e-3), self.v.t]
            else:
                table.pop(mid, None)

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self.tlog is not None:
            self.tlog.close()

    # -- per slow tick ---------------------------------------------------------------------------
    def poll(self, t: float) -> None:
        for index, (link, parser) in enumerate(zip(self.links, self.parsers)):
            self._rx_link = index
            for data in link.recv():
                try:
                    msgs = parser.parse_buffer(data)
                except Exception:   # pymavlink raises on some malformed frames even in robust mode
                    self.rx_errors += 1
                    msgs = None
                # A UDP datagram holds whole packets: whatever a bad one left half-parsed must not
                # make the parser wait for (and swallow) the next datagram's bytes.
                if parser.buf_index < len(parser.buf) or msgs is None:
                    parser.buf = bytearray()
                    parser.buf_index = 0
                    parser.expected_length = mavlink.HEADER_LEN_V1 + 2
                    parser.have_prefix_error = False
                for m in msgs or ():
                    self._handle(m)
                    if link is self.links[0]:
                        self._count_applied(m)
        self._rx_link = None
        self.check_upload_timeout()
        if self._param_queue:
            batch, self._param_queue = self._param_queue[:25], self._param_queue[25:]
            for i in batch:
                self.send_param(i)

    def _count_applied(self, m) -> None:
        """Unwrap the 8-bit MAVLink sequence of each companion source on the API link, so a lockstep
        gate can ask "has the packet the agent sent as its k-th been applied?" (k = the sender's
        ``total_packets_sent`` with pymavlink; senders start at seq 0). Lost packets do not stall it."""
        if m.get_type() == "BAD_DATA":
            return
        key = (m.get_srcSystem(), m.get_srcComponent())
        if key == (self.sysid, AUTOPILOT_COMPID):
            return
        seq = m.get_seq()
        last = self._seq_unwrapped.get(key)
        n = seq if last is None else last + ((seq - last) & 0xFF)
        self._seq_unwrapped[key] = n
        if n + 1 > self.applied_seq:
            self.applied_seq = n + 1

    def stream(self, t: float) -> None:
        # Each due message is packed once and goes to the links it is due on.
        due: dict[int, list[int]] = {}
        for i, table in enumerate(self.link_streams):
            for mid, st in table.items():
                if t + 1e-9 >= st[1]:
                    interval = st[0]
                    st[1] = st[1] + interval if t - st[1] < interval else t + interval
                    due.setdefault(mid, []).append(i)
        every_table = len(self.link_streams)
        for mid, targets in due.items():
            fn = self._senders.get(mid)
            if fn is None:
                continue
            self._sending.targets = None if len(targets) == every_table else targets
            try:
                fn()
            except (struct.error, OverflowError, ValueError, TypeError) as e:
                # A value that does not fit its field must cost one message, not the simulator.
                self.tx_errors += 1
                if self.tx_errors < 5:
                    log.warning("vehicle %d: could not send message %d: %s", self.sysid, mid, e)
            finally:
                self._sending.targets = None
        w = time.monotonic()
        if w - self._last_flush > 1.0:
            self._last_flush = w
            if self.tlog is not None:
                self.tlog.flush()
            for link in self.links:
                link.expire_peers()

    # -- dispatch --------------------------------------------------------------------------------
    def _handle(self, m) -> None:
        name = m.get_type()
        if name == "BAD_DATA":
            self.rx_errors += 1
            return
        self.rx_messages += 1
        if self.tlog is not None:
            try:
                self.tlog.write(self.unix_usec(), m.get_msgbuf())
            except Exception:
                pass
        h = self._handlers.get(name)
        if h is None:
            return
        ts = getattr(m, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            return
        tc = getattr(m, "target_component", None)
        if tc is not None and tc not in (0, AUTOPILOT_COMPID) and name not in ("HEARTBEAT",):
            return
        try:
            h(m)
        except Exception as e:   # a message we cannot act on must never stop the simulator
            self.rx_errors += 1
            w = time.monotonic()
            if w - self._last_reject_text >= 1.0:     # one line a second, however hard it is fuzzed
                self._last_reject_text = w
                self.v.statustext(4, f"Ignored {name}: {type(e).__name__}")

    def _ack(self, m, command: int, result: int) -> None:
        self.mav.command_ack_send(command=command, result=result, progress=0, result_param2=0,
                                  target_system=m.get_srcSystem(), target_component=m.get_srcComponent())

    def _on_heartbeat(self, m) -> None:
        if m.type == mavlink.MAV_TYPE_GCS:
            self.gcs_heartbeat_wall = time.monotonic()

    # -- commands --------------------------------------------------------------------------------
    def _on_command_long(self, m) -> None:
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        self._command(m, m.command, p, global_int=False)

    def _on_command_int(self, m) -> None:
        p = [m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z]
        if m.frame in (0, 3, 5, 6, 10, 11):    # x/y are degE7 for global frames
            p[4] = m.x / 1e7 if m.x != 0 or m.y != 0 else NAN
            p[5] = m.y / 1e7 if m.x != 0 or m.y != 0 else NAN
        self._command(m, m.command, p, global_int=True, frame=m.frame)

    def _command(self, m, cmd: int, p: list, global_int: bool, frame: int = 0) -> None:
        fn = getattr(self, f"_cmd_{cmd}", None)
        if fn is None:
            self._ack(m, cmd, UNSUPPORTED)
            return
        result = fn(m, p) if not global_int else fn(m, p, frame) if cmd in (192,) else fn(m, p)
        if result is not None:
            self._ack(m, cmd, result)

    def _cmd_400(self, m, p):     # COMPONENT_ARM_DISARM
        c, t = self.v.commander, self.v.t
        force = _finite(p[1]) and int(p[1]) == 21196
        if not _finite(p[0]):
            return DENIED
        if p[0] > 0.5:
            return c.arm(t, force)
        return c.disarm(t, force)

    def _cmd_22(self, m, p):      # NAV_TAKEOFF
        v, c, t = self.v, self.v.commander, self.v.t
        if c.crashed:
            return DENIED
        if v.flavour.name == "ardupilot":
            if not c.armed or c.mode != F.GUIDED:
                v.statustext(4, "Takeoff: must be armed and in GUIDED")
                return FAILED
            if not c.landed:
                return FAILED
            alt = p[6] if _finite(p[6]) and p[6] > 0 else 2.5
            v._guided_takeoff_alt = min(alt, v.fence_hi[2])
            v.navigator.guided_takeoff(v._guided_takeoff_alt)
            return ACCEPTED
        if not c.gps_ok:
            return TEMPORARILY_REJECTED
        if _finite(p[6]):
            # PX4 reads param7 as an AMSL altitude; keep the takeoff above 1 m and inside the box.
            rel = p[6] - (v.geo.alt0_m + v.home[2])
            if rel > 1.0:
                v.takeoff_override_m = min(rel, v.fence_hi[2] - v.home[2] - 1.0)
        return c.set_mode(F.TAKEOFF, t)

    def _cmd_21(self, m, p):      # NAV_LAND
        return self.v.commander.set_mode(F.LAND, self.v.t)

    def _cmd_20(self, m, p):      # NAV_RETURN_TO_LAUNCH
        return self.v.commander.set_mode(F.RTL, self.v.t)

    def _cmd_17(self, m, p):      # NAV_LOITER_UNLIM
        return self.v.commander.set_mode(F.HOLD, self.v.t)

    def _cmd_176(self, m, p):     # DO_SET_MODE
        if not _finite(p[0], p[1]):
            return DENIED
        return self._set_mode(int(p[0]), int(p[1]), int(p[2]) if _finite(p[2]) else 0)

    def _set_mode(self, base: int, main: int, sub: int) -> int:
        v = self.v
        if not base & 1:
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

    def _on_set_mode(self, m) -> None:
        v = self.v
        if m.target_system != self.sysid:
            return
        if v.flavour.name == "px4":
            custom = m.custom_mode
            mode = v.flavour.mode_from_custom(custom)
            res = DENIED if mode is None or not m.base_mode & 1 else v.commander.set_mode(mode, v.t)
            self._ack(m, 176, res)
        else:
            res = self._set_mode(m.base_mode | 1, m.custom_mode, 0)
            self._ack(m, 11, res)

    def _cmd_192(self, m, p, frame: int = 0):   # DO_REPOSITION
        v, c = self.v, self.v.commander
        if not c.armed:
            v.statustext(4, "Reposition rejected: vehicle not armed")
            return TEMPORARILY_REJECTED
        if any(isinstance(x, float) and math.isinf(x) for x in p):
            return DENIED
        x, y, z = v.position()
        if _finite(p[4], p[5]):
            if not (-90 <= p[4] <= 90 and -180 <= p[5] <= 180):
                return DENIED
            x, y, _ = v.geo.to_local(p[4], p[5], 0.0)
        if _finite(p[6]):
            z = v.home[2] + p[6] if frame in (3, 6) else p[6] - v.geo.alt0_m
        if not v.inside_fence(x, y, z):
            v.statustext(3, "Reposition rejected: target outside geofence")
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
            # ArduPilot Copter: outside GUIDED only with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (param2 bit 1),
            # the destination first, then the switch to GUIDED (FAILED if that is refused); the
            # destination carries no heading (param4 unused).
            change_mode = _finite(p[1]) and int(p[1]) & 1
            if c.mode != F.GUIDED and not change_mode:
                return DENIED
            x, y, z = v.fence_clamp(x, y, z)
            v.navigator.set_offboard(Setpoint(n=y, e=x, d=-z, yaw=NAN))
            if c.mode != F.GUIDED and c.set_mode(F.GUIDED, v.t) != ACCEPTED:
                return FAILED
        return ACCEPTED

    def _cmd_34(self, m, p):      # DO_ORBIT (PX4; ArduPilot Copter has no such command)
        v, c, nav = self.v, self.v.commander, self.v.navigator
        if v.flavour.name != "px4":
            return UNSUPPORTED
        if any(isinstance(x, float) and math.isinf(x) for x in p):
            return DENIED
        orbiting = c.mode == F.ORBIT
        # NaN: PX4's defaults, or what the orbit under way has (the MAVLink rule for each parameter).
        radius = p[0] if _finite(p[0]) else nav.orbit_radius if orbiting else N.ORBIT_RADIUS_MIN_M
        if not N.ORBIT_RADIUS_MIN_M <= abs(radius) <= N.ORBIT_RADIUS_MAX_M:
            v.statustext(3, "Orbit rejected: radius out of range")
            return DENIED
        speed = p[1] if _finite(p[1]) else nav.orbit_speed if orbiting else N.ORBIT_DEFAULT_SPEED
        yaw_mode = int(p[2]) if _finite(p[2]) and 0 <= p[2] <= 4 else N.ORBIT_YAW_TO_CENTER
        x, y, z = v.position()
        if orbiting:
            (x, y), z = nav.orbit_center, nav.orbit_z
        if _finite(p[4], p[5]):
            if not (-90 <= p[4] <= 90 and -180 <= p[5] <= 180):
                return DENIED
            x, y, _ = v.geo.to_local(p[4], p[5], 0.0)
        if _finite(p[6]):
            # AMSL whatever the frame, as PX4's orbit reads it (MAVSDK's do_orbit sends an AMSL altitude
            # in a COMMAND_INT framed GLOBAL_RELATIVE_ALT).
            z = p[6] - v.geo.alt0_m
        if not v.inside_fence(x, y, z):
            v.statustext(3, "Orbit rejected: centre outside geofence")
            return DENIED
        if c.landed or not c.armed:
            v.statustext(4, "Orbit rejected: not in the air")
            return TEMPORARILY_REJECTED
        nav.set_orbit(radius, speed, yaw_mode, (x, y), z)
        return ACCEPTED if orbiting else c.set_mode(F.ORBIT, v.t)

    def _cmd_178(self, m, p):     # DO_CHANGE_SPEED
        if not _finite(p[1]):
            return DENIED
        self.v.navigator.speed = p[1] if p[1] > 0 else NAN
        return ACCEPTED

    def _cmd_179(self, m, p):     # DO_SET_HOME
        v = self.v
        if _finite(p[0]) and p[0] > 0.5:
            x, y, z = v.position()
            v.home = (x, y, z - v.qp.gear_height_m)
        elif _finite(p[4], p[5], p[6]) and -90 <= p[4] <= 90 and -180 <= p[5] <= 180:
            home = v.geo.to_local(p[4], p[5], p[6])
            # A home the vehicle could never return to (or whose numbers overflow MAVLink's fields).
            if not (math.hypot(home[0], home[1]) < 100e3 and -1000.0 < home[2] < 10e3):
                return DENIED
            v.home = home
        else:
            return DENIED
        self.send_home()
        return ACCEPTED

    def _cmd_300(self, m, p):     # MISSION_START
        v = self.v
        if _finite(p[0]) and 0 <= p[0] < len(v.mission.items(0)):
            v.mission.current = int(p[0])
            v.mission.version += 1
        return v.commander.set_mode(F.MISSION, v.t)

    def _cmd_224(self, m, p):     # DO_SET_MISSION_CURRENT
        v = self.v
        if not _finite(p[0]) or not 0 <= p[0] < max(1, len(v.mission.items(0))):
            return DENIED
        v.mission.current = int(p[0])
        v.navigator.mission_index = int(p[0])
        v.navigator.phase = "start"
        self.send_mission_current()
        return ACCEPTED

    def _cmd_193(self, m, p):     # DO_PAUSE_CONTINUE
        v = self.v
        if not _finite(p[0]):
            return DENIED
        return v.commander.set_mode(F.MISSION if p[0] > 0.5 else F.HOLD, v.t)

    def _cmd_185(self, m, p):     # DO_FLIGHTTERMINATION
        if not _finite(p[0]):
            return DENIED
        if p[0] > 0.5:
            self.v.commander.terminate(self.v.t)
        return ACCEPTED

    def _cmd_511(self, m, p):     # SET_MESSAGE_INTERVAL
        if not _finite(p[0], p[1]):
            return DENIED
        mid, us = int(p[0]), p[1]
        if mid not in self._senders or mid in (AUTOPILOT_VERSION, GIMBAL_MANAGER_INFORMATION,
                                              GIMBAL_DEVICE_INFORMATION, GPS_GLOBAL_ORIGIN):
            return UNSUPPORTED
        link = self._rx_link
        if us == -1:
            self._set_rate(mid, 0.0, link)
        elif us == 0:
            hz = self.default_rates.get(mid, 0.0)
            self._set_rate(mid, self._lidar_hz if hz < 0 else hz, link)
        elif us > 0:
            self._set_rate(mid, min(50.0, 1e6 / us), link)   # telemetry runs at 50 Hz of simulated time
        else:
            return DENIED
        return ACCEPTED

    def _cmd_510(self, m, p):     # GET_MESSAGE_INTERVAL
        if not _finite(p[0]) or not 0 <= p[0] <= 65535:
            return DENIED
        mid = int(p[0])
        st = self.link_streams[self._rx_link or 0].get(mid)
        us = int(st[0] * 1e6) if st else (-1 if mid in self._senders else 0)
        self.mav.message_interval_send(message_id=mid & 0xFFFF, interval_us=us)
        return ACCEPTED

    def _cmd_512(self, m, p):     # REQUEST_MESSAGE
        if not _finite(p[0]):
            return DENIED
        mid = int(p[0])
        fn = self._senders.get(mid)
        if fn is None:
            return UNSUPPORTED
        self._ack(m, 512, ACCEPTED)
        fn()
        return None

    def _cmd_520(self, m, p):     # REQUEST_AUTOPILOT_CAPABILITIES
        self._ack(m, 520, ACCEPTED)
        self.send_autopilot_version()
        return None

    def _cmd_1000(self, m, p):    # DO_GIMBAL_MANAGER_PITCHYAW
        g = self.v.gimbal
        dev = p[6]
        if _finite(dev) and int(dev) not in (0, GIMBAL_DEVICE_ID, AUTOPILOT_COMPID):
            return DENIED
        if not g.allowed(m.get_srcSystem(), m.get_srcComponent()):
            return DENIED
        flags = int(p[4]) if _finite(p[4]) else 0
        lock = bool(flags & 16)
        if not (_finite(p[0]) or _finite(p[1])) and (_finite(p[2]) or _finite(p[3])):
            ok = g.command_rates(p[2], p[3])
        else:
            ok = g.command_angles(p[0], p[1], lock)
        return ACCEPTED if ok else DENIED

    def _cmd_1001(self, m, p):    # DO_GIMBAL_MANAGER_CONFIGURE
        g = self.v.gimbal
        dev = p[6]
        if _finite(dev) and int(dev) not in (0, GIMBAL_DEVICE_ID, AUTOPILOT_COMPID):
            return DENIED
        ok = g.configure(p[0], p[1], p[2], p[3], m.get_srcSystem(), m.get_srcComponent())
        if ok:
            self.send_gimbal_manager_status()
        return ACCEPTED if ok else DENIED

    def _cmd_205(self, m, p):     # DO_MOUNT_CONTROL (pitch deg, roll deg, yaw deg)
        ok = self.v.gimbal.command_angles(p[0], p[2], False)
        return ACCEPTED if ok else DENIED

    def _cmd_204(self, m, p):     # DO_MOUNT_CONFIGURE
        return ACCEPTED

    # -- setpoints -------------------------------------------------------------------------------
    def _on_sp_local(self, m) -> None:
        v = self.v
        mask = m.type_mask
        use_pos = [not mask & b for b in (1, 2, 4)]
        use_vel = [not mask & b for b in (8, 16, 32)]
        use_acc = [not mask & b for b in (64, 128, 256)]
        pos = [m.x, m.y, m.z]
        vel = [m.vx, m.vy, m.vz]
        acc = [m.afx, m.afy, m.afz]
        vals = ([p for p, u in zip(pos, use_pos) if u] + [x for x, u in zip(vel, use_vel) if u]
                + [a for a, u in zip(acc, use_acc) if u])
        if any(math.isinf(x) for x in vals):
            return
        yaw = m.yaw if not mask & 1024 and math.isfinite(m.yaw) else NAN
        yaw_rate = m.yaw_rate if not mask & 2048 and math.isfinite(m.yaw_rate) else NAN
        frame = m.coordinate_frame
        s = v.body.state
        n, e, d = [pos[i] if use_pos[i] and math.isfinite(pos[i]) else NAN for i in range(3)]
        vn, ve, vd = [vel[i] if use_vel[i] and math.isfinite(vel[i]) else NAN for i in range(3)]
        an, ae, ad = [acc[i] if use_acc[i] and math.isfinite(acc[i]) else NAN for i in range(3)]
        if frame in (8, 9):   # BODY_NED / BODY_OFFSET_NED: heading-aligned, positions relative to the vehicle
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
            if frame == 9 and yaw == yaw:
                yaw = s.yaw + yaw
        elif frame == 7:      # LOCAL_OFFSET_NED
            world = (s.x + e if e == e else NAN, s.y + n if n == n else NAN, s.z - d if d == d else NAN)
        elif frame == 1:
            wx, wy, wz = v.local_to_world(n if n == n else 0.0, e if e == e else 0.0, d if d == d else 0.0)
            world = (wx if e == e else NAN, wy if n == n else NAN, wz if d == d else NAN)
        else:
            return
        self._apply_setpoint(world, (vn, ve, vd), yaw, yaw_rate, (an, ae, ad))

    def _on_sp_global(self, m) -> None:
        v = self.v
        mask = m.type_mask
        if m.coordinate_frame not in (0, 3, 5, 6, 10, 11):
            return
        use_pos = not mask & 7
        vals = [m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.alt]
        if any(math.isinf(x) for x in vals):
            return
        world = (NAN, NAN, NAN)
        if use_pos:
            lat, lon = m.lat_int / 1e7, m.lon_int / 1e7
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or not math.isfinite(m.alt):
                return
            x, y, _ = v.geo.to_local(lat, lon, 0.0)
            if m.coordinate_frame in (3, 6):
                z = v.home[2] + m.alt
            elif m.coordinate_frame in (10, 11):
                z = v.terrain_at(x, y) + m.alt
            else:
                z = m.alt - v.geo.alt0_m
            world = (x, y, z)
        vel = tuple(x if not mask & b and math.isfinite(x) else NAN for x, b in ((m.vx, 8), (m.vy, 16), (m.vz, 32)))
        acc = tuple(x if not mask & b and math.isfinite(x) else NAN for x, b in ((m.afx, 64), (m.afy, 128), (m.afz, 256)))
        yaw = m.yaw if not mask & 1024 and math.isfinite(m.yaw) else NAN
        yaw_rate = m.yaw_rate if not mask & 2048 and math.isfinite(m.yaw_rate) else NAN
        self._apply_setpoint(world, vel, yaw, yaw_rate, acc)

    def _on_sp_attitude(self, m) -> None:
        """SET_ATTITUDE_TARGET: type_mask bits 1/2/4 ignore the body rates, 64 the thrust, 128 the attitude."""
        mask = m.type_mask
        if mask & 64:
            return      # PX4 needs a thrust with an attitude or rate setpoint
        thrust = m.thrust
        if not math.isfinite(thrust):
            return
        att = None
        if not mask & 128:
            q = tuple(m.q)
            n2 = sum(x * x for x in q)
            if not all(math.isfinite(x) for x in q) or not 0.5 < n2 < 1.5:
                return
            k = 1.0 / math.sqrt(n2)
            att = tuple(x * k for x in q)
        rates = None
        if (mask & 7) != 7:
            r = (m.body_roll_rate if not mask & 1 else 0.0, m.body_pitch_rate if not mask & 2 else 0.0,
                 m.body_yaw_rate if not mask & 4 else 0.0)
            if not all(math.isfinite(x) for x in r):
                return
            rates = r
        if att is None and rates is None:
            return
        self.v.offboard_setpoint(Setpoint(attitude=att, body_rates=rates, thrust=max(0.0, min(1.0, thrust))))

    def _apply_setpoint(self, world, vel, yaw, yaw_rate, acc=(NAN, NAN, NAN)) -> None:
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

    # -- parameters ------------------------------------------------------------------------------
    def send_param(self, index: int) -> None:
        ps = self.v.params
        if not 0 <= index < len(ps.names):
            return
        name = ps.names[index]
        d = ps.defs[name]
        self.mav.param_value_send(param_id=name.encode(), param_value=self.v.flavour.encode_param(d.type, ps.values[name]),
                                  param_type=d.type, param_count=len(ps.names), param_index=index)

    def _on_param_list(self, m) -> None:
        self._param_queue = list(range(len(self.v.params.names)))

    @staticmethod
    def _name(m) -> str:
        pid = m.param_id
        if isinstance(pid, bytes):
            pid = pid.decode("ascii", "replace")
        return pid.split("\x00", 1)[0]

    def _on_param_read(self, m) -> None:
        ps = self.v.params
        if m.param_index >= 0:
            self.send_param(m.param_index)
            return
        i = ps.index.get(self._name(m))
        if i is not None:
            self.send_param(i)

    def _on_param_set(self, m) -> None:
        v = self.v
        ps = v.params
        name = self._name(m)
        i = ps.index.get(name)
        if i is None:
            return
        d = ps.defs[name]
        value = v.flavour.decode_param(d.type, m.param_value)
        if name in ("MAV_SYS_ID", "SYSID_THISMAV"):
            v.statustext(4, f"{name} takes effect after a restart")
            self.send_param(i)
            return
        ps.set(name, value)
        self.send_param(i)

    # -- mission protocol ------------------------------------------------------------------------
    def _mission_ack(self, m, result: int, mission_type: int) -> None:
        self.mav.mission_ack_send(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(),
                                  type=result, mission_type=mission_type)

    def _on_mission_count(self, m) -> None:
        mt = getattr(m, "mission_type", 0)
        if mt not in (0, 1, 2):
            self._mission_ack(m, M.UNSUPPORTED, mt)
            return
        if m.count > M.MAX_ITEMS:
            self._mission_ack(m, M.NO_SPACE, mt)
            return
        if m.count == 0:
            self.v.mission.clear(mt)
            self._mission_ack(m, M.ACCEPTED, mt)
            return
        up = M.Upload(mt, m.count, (m.get_srcSystem(), m.get_srcComponent()))
        self.v.mission.upload = up
        self._request_item(up, 0)

    def _request_item(self, up: M.Upload, seq: int) -> None:
        up.last_request_wall = time.monotonic()
        if up.use_int:
            self.mav.mission_request_int_send(target_system=up.peer[0], target_component=up.peer[1], seq=seq,
                                              mission_type=up.mission_type)
        else:
            self.mav.mission_request_send(target_system=up.peer[0], target_component=up.peer[1], seq=seq,
                                          mission_type=up.mission_type)

    def _on_mission_item(self, m) -> None:
        up = self.v.mission.upload
        mt = getattr(m, "mission_type", 0)
        if m.current == 2 and mt == 0 and self.v.flavour.name == "ardupilot":
            self._guided_item(m)
            return
        if up is None or mt != up.mission_type:
            return
        use_int = m.get_type() == "MISSION_ITEM_INT"
        if m.seq != len(up.items):
            # A repeat of an item already taken: ask for the one wanted, as PX4 does.
            if m.seq < len(up.items):
                self._request_item(up, len(up.items))
            else:
                self._mission_ack(m, M.INVALID_SEQUENCE, mt)
            return
        item = M.item_from_msg(m, use_int)
        res = M.validate_item(item)
        if res != M.ACCEPTED:
            self.v.mission.upload = None
            self._mission_ack(m, res, mt)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            up.use_int = use_int or up.use_int
            self._request_item(up, len(up.items))
        else:
            self.v.mission.commit(mt, up.items)
            self.v.mission.upload = None
            self._mission_ack(m, M.ACCEPTED, mt)

    def _guided_item(self, m) -> None:
        """ArduPilot's guided waypoint: a lone MISSION_ITEM(_INT) with current = 2, outside any upload, is
        where to fly now in GUIDED (MAVProxy's `guided LAT LON ALT`, QGroundControl's "go to location");
        answered with a MISSION_ACK, ERROR outside GUIDED."""
        v = self.v
        item = M.item_from_msg(m, m.get_type() == "MISSION_ITEM_INT")
        if M.validate_item(item) != M.ACCEPTED or item["command"] != 16 or v.commander.mode != F.GUIDED:
            self._mission_ack(m, M.ERROR, 0)
            return
        x, y, z = v.navigator.item_position(item)
        if not v.inside_fence(x, y, z):
            self._mission_ack(m, M.ERROR, 0)
            return
        v.navigator.set_offboard(Setpoint(n=y, e=x, d=-z, yaw=NAN))
        self._mission_ack(m, M.ACCEPTED, 0)

    def check_upload_timeout(self) -> None:
        up = self.v.mission.upload
        if up is None:
            return
        if time.monotonic() - up.last_request_wall > 0.5:
            up.retries += 1
            if up.retries > 5:
                self.v.mission.upload = None
                self.mav.mission_ack_send(target_system=up.peer[0], target_component=up.peer[1],
                                          type=M.OPERATION_CANCELLED, mission_type=up.mission_type)
            else:
                self._request_item(up, len(up.items))

    def _on_mission_request_list(self, m) -> None:
        mt = getattr(m, "mission_type", 0)
        if mt not in (0, 1, 2):
            self._mission_ack(m, M.UNSUPPORTED, mt)
            return
        self.mav.mission_count_send(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(),
                                    count=len(self.v.mission.items(mt)), mission_type=mt)

    def _on_mission_request(self, m) -> None:
        mt = getattr(m, "mission_type", 0)
        items = self.v.mission.items(mt)
        if not 0 <= m.seq < len(items):
            self._mission_ack(m, M.INVALID_SEQUENCE, mt)
            return
        it = items[m.seq]
        current = 1 if (mt == 0 and m.seq == self.v.mission.current) else 0
        common = dict(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(), seq=it["seq"],
                      frame=it["frame"], command=it["command"], current=current, autocontinue=it["autocontinue"],
                      param1=it["param1"], param2=it["param2"], param3=it["param3"], param4=it["param4"],
                      z=it["z"], mission_type=mt)
        if m.get_type() == "MISSION_REQUEST_INT":
            self.mav.mission_item_int_send(x=it["x"], y=it["y"], **common)
        else:
            glob = it["frame"] in (0, 3, 10)
            self.mav.mission_item_send(x=it["x"] / 1e7 if glob else float(it["x"]),
                                       y=it["y"] / 1e7 if glob else float(it["y"]), **common)

    def _on_mission_ack(self, m) -> None:
        pass   # the end of a download; nothing to do

    def _on_mission_clear(self, m) -> None:
        mt = getattr(m, "mission_type", 0)
        if mt == 255:                          # MAV_MISSION_TYPE_ALL
            for k in (0, 1, 2):
                self.v.mission.clear(k)
        elif mt in (0, 1, 2):
            self.v.mission.clear(mt)
        else:
            self._mission_ack(m, M.UNSUPPORTED, mt)
            return
        self._mission_ack(m, M.ACCEPTED, mt)

    def _on_mission_set_current(self, m) -> None:
        v = self.v
        if 0 <= m.seq < len(v.mission.items(0)):
            v.mission.current = m.seq
            v.navigator.mission_index = m.seq
            v.navigator.phase = "start"
        self.send_mission_current()

    # -- misc ------------------------------------------------------------------------------------
    def _on_manual_control(self, m) -> None:
        """A joystick over MAVLink (QGroundControl's, MAVSDK's manual_control): x pitch, y roll, r yaw in
        -1000..1000, z throttle 0..1000 with 500 the centre, as PX4 reads them; INT16_MAX marks an
        axis as absent (centred)."""
        v = self.v
        if m.target != self.sysid or v.flavour.name != "px4" or int(v.params.get("COM_RC_IN_MODE", 3)) in (0, 4):
            return
        axes = []
        for value, centre in ((m.x, 0), (m.y, 0), (m.z, 500), (m.r, 0)):
            if value == INT16_MAX:
                value = centre
            if centre:
                value = 2 * value - 1000      # throttle 0..1000 -> -1000..1000
            axes.append(max(-1.0, min(1.0, value / 1000.0)))
        v.sticks, v.sticks_t = tuple(axes), v.t

    def _on_ping(self, m) -> None:
        if m.target_system == 0 and m.target_component == 0:
            self.mav.ping_send(time_usec=m.time_usec, seq=m.seq, target_system=m.get_srcSystem(),
                               target_component=m.get_srcComponent())

    def _on_timesync(self, m) -> None:
        if m.tc1 == 0:
            self.mav.timesync_send(tc1=int(self.v.t * 1e9), ts1=m.ts1)

    def _on_ftp(self, m) -> None:
        """The simulator has no file system to serve: NAK every MAVFTP request at once, so clients
        (MAVProxy's parameter fetch, QGroundControl's metadata) fall back to the plain protocols
        instead of waiting out their FTP timeouts."""
        req = bytes(m.payload)
        if len(req) < 12:
            return
        opcode = req[3]
        if opcode in (128, 129):       # an ACK/NAK sent to us: nothing to answer
            return
        err = 10 if opcode in (4, 6, 7, 8, 9, 13) else 7   # FileNotFound for opens/lists, else UnknownCommand
        out = bytearray(251)
        seq = (int.from_bytes(req[0:2], "little") + 1) & 0xFFFF   # a reply carries the request's seq + 1
        out[0:2] = seq.to_bytes(2, "little")
        out[2] = req[2]                # session
        out[3] = 129                   # NAK
        out[4] = 1                     # size of data: the error code
        out[5] = opcode                # req_opcode
        out[12] = err
        self.mav.file_transfer_protocol_send(target_network=0, target_system=m.get_srcSystem(),
                                             target_component=m.get_srcComponent(), payload=list(out))

    def _on_request_data_stream(self, m) -> None:
        hz = float(m.req_message_rate) if m.start_stop else 0.0
        groups = DATA_STREAM_GROUPS.keys() if m.req_stream_id == 0 else [m.req_stream_id]
        for g in groups:
            for mid in DATA_STREAM_GROUPS.get(g, ()):
                self._set_rate(mid, min(50.0, hz), self._rx_link)

    def _on_gimbal_set_attitude(self, m) -> None:
        g = self.v.gimbal
        if m.gimbal_device_id not in (0, GIMBAL_DEVICE_ID, AUTOPILOT_COMPID):
            return
        if not g.allowed(m.get_srcSystem(), m.get_srcComponent()):
            return
        q = list(m.q)
        lock = bool(m.flags & 16) or bool(m.flags & 64)
        if all(math.isfinite(x) for x in q) and abs(sum(x * x for x in q) - 1.0) < 0.1:
            _, pitch, yaw = euler_from_quat(tuple(q))
            g.command_angles(math.degrees(pitch), math.degrees(yaw), lock)
        elif all(math.isnan(x) for x in q):
            g.command_rates(math.degrees(m.angular_velocity_y), math.degrees(m.angular_velocity_z))

    def _on_gimbal_set_pitchyaw(self, m) -> None:
        g = self.v.gimbal
        if m.gimbal_device_id not in (0, GIMBAL_DEVICE_ID, AUTOPILOT_COMPID):
            return
        if not g.allowed(m.get_srcSystem(), m.get_srcComponent()):
            return
        lock = bool(m.flags & 16) or bool(m.flags & 64)
        if math.isfinite(m.pitch) or math.isfinite(m.yaw):
            g.command_angles(math.degrees(m.pitch), math.degrees(m.yaw), lock)
        else:
            g.command_rates(math.degrees(m.pitch_rate), math.degrees(m.yaw_rate))

    # -- outgoing messages -----------------------------------------------------------------------
    def keepalive(self, quiet_s: float = 1.0) -> None:
        """A HEARTBEAT if none went out for ``quiet_s`` wall seconds: clients watch the link on the wall
        clock (MAVSDK drops a system after 3 s), so while simulated time is held (a lockstep master
        waiting for a participant) the link must still look alive. It moves nothing, and says nothing
        new: it repeats the last heartbeat the stream sent (the present state only before the first).
        Sent at a moment of the wall clock, a heartbeat with news (a mode taken, arming) would let an
        agent waiting for that news see it on a step that depends on this machine's speed (seen: a
        take-off that ended 0.1 s early in one run of three)."""
        if time.monotonic() - self._last_hb_wall >= quiet_s:
            self.send_heartbeat(repeat=True)

    def send_heartbeat(self, repeat: bool = False) -> None:
        self._last_hb_wall = time.monotonic()
        if repeat and self._last_hb_fields is not None:
            self.mav.heartbeat_send(**self._last_hb_fields)
            return
        v = self.v
        c = v.commander
        if c.crashed:
            status = mavlink.MAV_STATE_EMERGENCY
        elif c.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE if c.armed else mavlink.MAV_STATE_STANDBY
        fields = dict(type=mavlink.MAV_TYPE_QUADROTOR, autopilot=v.flavour.autopilot,
                      base_mode=v.flavour.base_mode(c.mode, c.armed),
                      custom_mode=v.flavour.custom_mode(c.mode), system_status=status)
        if not repeat:
            self._last_hb_fields = fields
        self.mav.heartbeat_send(**fields)

    def sensor_health(self) -> int:
        v = self.v
        c = v.commander
        h = SENSORS
        if not c.gps_ok:
            h &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if c.prearm_failure():
            h &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if c.crashed:
            h &= ~(mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS)
        low, crit, _ = v.battery_thresholds()
        if v.battery.remaining <= crit:
            h &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        if c.failsafe == "geofence":
            h &= ~mavlink.MAV_SYS_STATUS_GEOFENCE
        return h

    def send_sys_status(self) -> None:
        b = self.v.battery
        self.mav.sys_status_send(
            onboard_control_sensors_present=SENSORS, onboard_control_sensors_enabled=SENSORS,
            onboard_control_sensors_health=self.sensor_health(), load=250,
            voltage_battery=min(UINT16_MAX - 1, int(b.voltage_v * 1000)), current_battery=min(INT16_MAX, int(b.current_a * 100)),
            battery_remaining=int(round(b.remaining * 100)), drop_rate_comm=0, errors_comm=0,
            errors_count1=0, errors_count2=0, errors_count3=0, errors_count4=0,
            onboard_control_sensors_present_extended=0, onboard_control_sensors_enabled_extended=0,
            onboard_control_sensors_health_extended=0)

    def send_system_time(self) -> None:
        self.mav.system_time_send(time_unix_usec=self.unix_usec(), time_boot_ms=self.boot_ms())

    def _global(self):
        s = self.v.body.state
        return self.v.geo.to_geodetic(s.x, s.y, s.z)

    def send_gps_raw(self) -> None:
        v = self.v
        s = v.body.state
        ok = v.commander.gps_ok
        lat, lon, alt = self._global()
        vel = math.hypot(s.vx, s.vy)
        cog = int(math.degrees(math.atan2(s.vx, s.vy)) % 360.0 * 100) if vel > 0.2 else UINT16_MAX
        self.mav.gps_raw_int_send(
            time_usec=int(v.t * 1e6), fix_type=3 if ok else 0, lat=int(lat * 1e7) if ok else 0,
            lon=int(lon * 1e7) if ok else 0, alt=int(alt * 1000) if ok else 0, eph=80, epv=120,
            vel=min(UINT16_MAX - 1, int(vel * 100)), cog=cog, satellites_visible=14 if ok else 0,
            alt_ellipsoid=int((alt + 48.0) * 1000), h_acc=400, v_acc=600, vel_acc=200, hdg_acc=0, yaw=0)

    def send_attitude(self) -> None:
        s = self.v.body.state
        self.mav.attitude_send(time_boot_ms=self.boot_ms(), roll=s.roll, pitch=s.pitch,
                               yaw=(s.yaw + math.pi) % (2 * math.pi) - math.pi,
                               rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r)

    def send_attitude_q(self) -> None:
        s = self.v.body.state
        q = quat_from_euler(s.roll, s.pitch, s.yaw)
        self.mav.attitude_quaternion_send(time_boot_ms=self.boot_ms(), q1=q[0], q2=q[1], q3=q[2], q4=q[3],
                                          rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r, repr_offset_q=[0, 0, 0, 0])

    def send_local_position(self) -> None:
        v = self.v
        s = v.body.state
        n, e, d = v.world_to_local(s.x, s.y, s.z - v.qp.gear_height_m)
        self.mav.local_position_ned_send(time_boot_ms=self.boot_ms(), x=n, y=e, z=d, vx=s.vy, vy=s.vx, vz=-s.vz)

    def send_odometry(self) -> None:
        """The estimator's odometry as PX4 sends it: pose in LOCAL_NED, velocity and rates in BODY_FRD;
        covariances unknown (NaN first elements)."""
        v = self.v
        s = v.body.state
        n, e, d = v.world_to_local(s.x, s.y, s.z - v.qp.gear_height_m)
        bx, by, bz = ned_to_body(s.roll, s.pitch, s.yaw, s.vy, s.vx, -s.vz)
        unknown = [NAN] + [0.0] * 20
        self.mav.odometry_send(time_usec=int(v.t * 1e6), frame_id=1, child_frame_id=12, x=n, y=e, z=d,
                               q=list(quat_from_euler(s.roll, s.pitch, s.yaw)), vx=bx, vy=by, vz=bz,
                               rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r, pose_covariance=unknown,
                               velocity_covariance=unknown, reset_counter=0, estimator_type=8, quality=100)

    def send_highres_imu(self) -> None:
        """Accelerometer (JSBSim's specific force), gyro, magnetometer (the world's field turned into the
        body) and barometer, body FRD; all fields updated."""
        v = self.v
        s = v.body.state
        ax, ay, az = v.body.specific_force()
        mx, my, mz = ned_to_body(s.roll, s.pitch, s.yaw, *EARTH_FIELD_NED_GAUSS)
        press, temp, alt = _baro(v.geo.alt0_m + s.z)
        self.mav.highres_imu_send(time_usec=int(v.t * 1e6), xacc=ax, yacc=ay, zacc=az, xgyro=s.p, ygyro=s.q,
                                  zgyro=s.r, xmag=mx, ymag=my, zmag=mz, abs_pressure=press, diff_pressure=0.0,
                                  pressure_alt=alt, temperature=temp, fields_updated=0x1FFF, id=0)

    def send_orbit_status(self) -> None:
        """The orbit under way (QGroundControl draws it from this); nothing outside ORBIT mode."""
        v = self.v
        if v.commander.mode != F.ORBIT:
            return
        nav = v.navigator
        (cx, cy), z = nav.orbit_center, nav.orbit_z
        lat, lon, alt = v.geo.to_geodetic(cx, cy, z)
        self.mav.orbit_execution_status_send(time_usec=int(v.t * 1e6), radius=nav.orbit_radius, frame=0,
                                             x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt)

    def send_scaled_pressure(self) -> None:
        press, temp, _ = _baro(self.v.geo.alt0_m + self.v.body.state.z)
        self.mav.scaled_pressure_send(time_boot_ms=self.boot_ms(), press_abs=press, press_diff=0.0,
                                      temperature=int(round(temp * 100)), temperature_press_diff=0)

    def send_global_position(self) -> None:
        v = self.v
        s = v.body.state
        lat, lon, alt = v.geo.to_geodetic(s.x, s.y, s.z - v.qp.gear_height_m)
        rel = (s.z - v.qp.gear_height_m) - v.home[2]
        hdg = int(math.degrees(s.yaw) % 360.0 * 100) % 36000
        self.mav.global_position_int_send(
            time_boot_ms=self.boot_ms(), lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)),
            alt=int(alt * 1000), relative_alt=int(rel * 1000), vx=int(s.vy * 100), vy=int(s.vx * 100),
            vz=int(-s.vz * 100), hdg=hdg)

    def send_altitude(self) -> None:
        v = self.v
        s = v.body.state
        z = s.z - v.qp.gear_height_m
        amsl = v.geo.alt0_m + z
        self.mav.altitude_send(time_usec=int(v.t * 1e6), altitude_monotonic=amsl, altitude_amsl=amsl,
                               altitude_local=z - v.origin[2], altitude_relative=z - v.home[2],
                               altitude_terrain=max(0.0, v.body.height_above_ground),
                               bottom_clearance=max(0.0, v.body.height_above_ground))

    def send_vfr_hud(self) -> None:
        v = self.v
        s = v.body.state
        gs = math.hypot(s.vx, s.vy)
        thr = int(100 * v.controller.thrust_n / (v.qp.max_thrust_n * 4)) if v.commander.armed else 0
        self.mav.vfr_hud_send(airspeed=gs, groundspeed=gs, heading=int(math.degrees(s.yaw) % 360.0),
                              throttle=max(0, min(100, thr)), alt=v.geo.alt0_m + s.z - v.qp.gear_height_m, climb=s.vz)

    def send_battery(self) -> None:
        v = self.v
        b = v.battery
        cells = v.qp.battery_cells
        cell_mv = min(UINT16_MAX - 1, int(b.voltage_v / cells * 1000))
        volts = [cell_mv] * cells + [UINT16_MAX] * (10 - cells)
        low, crit, emerg = v.battery_thresholds()
        state = 4 if b.remaining <= emerg else 3 if b.remaining <= crit else 2 if b.remaining <= low else 1
        remaining_s = int(b.remaining * v.battery_capacity_mah() * 3.6 / max(b.current_a, 0.1))
        self.mav.battery_status_send(
            id=0, battery_function=mavlink.MAV_BATTERY_FUNCTION_ALL, type=mavlink.MAV_BATTERY_TYPE_LIPO,
            temperature=INT16_MAX, voltages=volts, current_battery=min(INT16_MAX, int(b.current_a * 100)),
            current_consumed=int(b.consumed_mah), energy_consumed=-1, battery_remaining=int(round(b.remaining * 100)),
            time_remaining=remaining_s, charge_state=state, voltages_ext=[0, 0, 0, 0], mode=0, fault_bitmask=0)

    def send_home(self) -> None:
        v = self.v
        if not v.home_valid:
            return
        hx, hy, hz = v.home
        lat, lon, alt = v.geo.to_geodetic(hx, hy, hz)
        n, e, d = v.world_to_local(hx, hy, hz)
        self.mav.home_position_send(latitude=int(round(lat * 1e7)), longitude=int(round(lon * 1e7)),
                                    altitude=int(alt * 1000), x=n, y=e, z=d, q=[1.0, 0.0, 0.0, 0.0],
                                    approach_x=0.0, approach_y=0.0, approach_z=0.0, time_usec=int(v.t * 1e6))

    def send_gps_origin(self) -> None:
        v = self.v
        ox, oy, oz = v.origin
        lat, lon, alt = v.geo.to_geodetic(ox, oy, oz)
        self.mav.gps_global_origin_send(latitude=int(round(lat * 1e7)), longitude=int(round(lon * 1e7)),
                                        altitude=int(alt * 1000), time_usec=int(v.t * 1e6))

    def send_extended_sys_state(self) -> None:
        self.mav.extended_sys_state_send(vtol_state=0, landed_state=self.v.commander.landed_state)

    def send_mission_current(self) -> None:
        v = self.v
        n = len(v.mission.items(0))
        running = v.commander.mode == F.MISSION
        # MISSION_STATE: NO_MISSION 1, NOT_STARTED 2, ACTIVE 3, COMPLETE 5
        state = 1 if n == 0 else 5 if v.navigator.mission_finished() else 3 if running else 2
        self.mav.mission_current_send(seq=min(v.mission.current, max(n - 1, 0)), total=n, mission_state=state,
                                      mission_mode=1 if running else 0)

    def send_mission_reached(self, seq: int) -> None:
        self.mav.mission_item_reached_send(seq=seq)

    def send_statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity=severity, text=text[:50].encode("ascii", "replace"), id=0, chunk_seq=0)

    def send_autopilot_version(self) -> None:
        v = self.v
        self.mav.autopilot_version_send(
            capabilities=v.flavour.capabilities, flight_sw_version=v.flavour.flight_sw_version,
            middleware_sw_version=0, os_sw_version=0, board_version=0,
            flight_custom_version=list(b"d3arcsim"), middleware_custom_version=[0] * 8,
            os_custom_version=[0] * 8, vendor_id=0x26AC, product_id=0x0011, uid=self.uid, uid2=[0] * 18)

    def _sensor_layout(self, n: int):
        """Per-sensor body quaternions and horizontal field of view (each LiDAR reads the nearest thing
        in its sector): fixed in the body frame, so computed once per sensor count."""
        lay = getattr(self, "_layout", None)
        if lay is not None and lay[0] == n:
            return lay
        quats = [list(quat_from_euler(0.0, 0.0, math.radians(i * 360.0 / n))) for i in range(n)]
        self._layout = (n, quats, math.radians(360.0 / n))
        return self._layout

    def send_distance_sensors(self) -> None:
        v = self.v
        n = len(v.lidar_ranges)
        if n == 0:
            return
        _, quats, hfov = self._sensor_layout(n)
        max_cm = int(v.lidar_max * 100)
        ms = self.boot_ms()
        send = self.mav.distance_sensor_send
        for i, r in enumerate(v.lidar_ranges):
            hit = r < v.lidar_max
            send(time_boot_ms=ms, min_distance=10, max_distance=max_cm,
                 current_distance=min(int(r * 100), UINT16_MAX - 1) if hit else max_cm + 1,
                 type=mavlink.MAV_DISTANCE_SENSOR_LASER, id=i, orientation=mavlink.MAV_SENSOR_ROTATION_CUSTOM,
                 covariance=255, horizontal_fov=hfov, vertical_fov=0.05, quaternion=quats[i],
                 signal_quality=100 if hit else 0)
        if v.range_down is not None:
            # The downward sensor comes after the LiDARs, facing down (MAV_SENSOR_ROTATION_PITCH_270),
            # as PX4 reports a downward rangefinder.
            r = v.range_down
            hit = r < v.lidar_max
            send(time_boot_ms=ms, min_distance=10, max_distance=max_cm,
                 current_distance=min(int(r * 100), UINT16_MAX - 1) if hit else max_cm + 1,
                 type=mavlink.MAV_DISTANCE_SENSOR_LASER, id=n, orientation=mavlink.MAV_SENSOR_ROTATION_PITCH_270,
                 covariance=255, horizontal_fov=0.05, vertical_fov=0.05, quaternion=[0.0] * 4,
                 signal_quality=100 if hit else 0)

    def send_obstacle_distance(self) -> None:
        v = self.v
        if not v.lidar_ranges:
            return
        max_cm = int(v.lidar_max * 100)
        # The whole scan, one sector per ray (the LiDARs' rays, not their sector minima).
        dist = [min(int(r * 100), UINT16_MAX - 1) if r < v.lidar_max else max_cm + 1 for r in v.lidar_scan]
        dist += [UINT16_MAX] * (72 - len(dist))   # the message's 72 slots; the scan's rays fill the first
        self.mav.obstacle_distance_send(time_usec=int(v.t * 1e6), sensor_type=mavlink.MAV_DISTANCE_SENSOR_LASER,
                                        distances=dist, increment=int(SCAN_STEP_DEG), min_distance=10,
                                        max_distance=max_cm, increment_f=SCAN_STEP_DEG, angle_offset=0.0,
                                        frame=mavlink.MAV_FRAME_BODY_FRD)

    def send_gimbal_manager_info(self) -> None:
        g = self.v.gimbal
        self.mav.gimbal_manager_information_send(
            time_boot_ms=self.boot_ms(), cap_flags=GIMBAL_CAPS, gimbal_device_id=GIMBAL_DEVICE_ID,
            roll_min=0.0, roll_max=0.0, pitch_min=math.radians(g.PITCH_MIN), pitch_max=math.radians(g.PITCH_MAX),
            yaw_min=math.radians(g.YAW_MIN), yaw_max=math.radians(g.YAW_MAX))

    def send_gimbal_device_info(self) -> None:
        g = self.v.gimbal
        self.mav.gimbal_device_information_send(
            time_boot_ms=self.boot_ms(), vendor_name=b"D3ARC", model_name=b"sim 2-axis gimbal", custom_name=b"",
            firmware_version=1, hardware_version=1, uid=self.uid, cap_flags=GIMBAL_CAPS & 0xFFFF,
            custom_cap_flags=0, roll_min=0.0, roll_max=0.0, pitch_min=math.radians(g.PITCH_MIN),
            pitch_max=math.radians(g.PITCH_MAX), yaw_min=math.radians(g.YAW_MIN), yaw_max=math.radians(g.YAW_MAX),
            gimbal_device_id=GIMBAL_DEVICE_ID, cap_flags2=0)

    def send_gimbal_manager_status(self) -> None:
        g = self.v.gimbal
        self.mav.gimbal_manager_status_send(
            time_boot_ms=self.boot_ms(), flags=g.device_flags(), gimbal_device_id=GIMBAL_DEVICE_ID,
            primary_control_sysid=g.primary[0], primary_control_compid=g.primary[1],
            secondary_control_sysid=g.secondary[0], secondary_control_compid=g.secondary[1])

    def send_gimbal_attitude(self) -> None:
        g = self.v.gimbal
        q = g.quaternion()
        self.mav.gimbal_device_attitude_status_send(
            target_system=0, target_component=0, time_boot_ms=self.boot_ms(), flags=g.device_flags(), q=list(q),
            angular_velocity_x=0.0, angular_velocity_y=math.radians(g.rate_pitch),
            angular_velocity_z=math.radians(g.rate_yaw), failure_flags=0, delta_yaw=math.radians(g.yaw_rel),
            delta_yaw_velocity=math.radians(g.rate_yaw), gimbal_device_id=GIMBAL_DEVICE_ID)
