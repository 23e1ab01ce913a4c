"""The vehicle's telemetry, as PX4's mavlink streams: what each message says (``Telemetry.send_*``), the
default rates of PX4 and of ArduPilot, and ArduPilot's REQUEST_DATA_STREAM groups.

When a message is due, and on which links, is the endpoint's (endpoint.py): this module only packs
what the vehicle is doing now. Every time field comes from the simulation clock.
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import (
    MAVLINK_MSG_ID_ALTITUDE as ALTITUDE,
    MAVLINK_MSG_ID_ATTITUDE as ATTITUDE,
    MAVLINK_MSG_ID_ATTITUDE_QUATERNION as ATTITUDE_QUATERNION,
    MAVLINK_MSG_ID_AUTOPILOT_VERSION as AUTOPILOT_VERSION,
    MAVLINK_MSG_ID_BATTERY_STATUS as BATTERY_STATUS,
    MAVLINK_MSG_ID_DISTANCE_SENSOR as DISTANCE_SENSOR,
    MAVLINK_MSG_ID_EXTENDED_SYS_STATE as EXTENDED_SYS_STATE,
    MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS as GIMBAL_DEVICE_ATTITUDE_STATUS,
    MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION as GIMBAL_DEVICE_INFORMATION,
    MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION as GIMBAL_MANAGER_INFORMATION,
    MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS as GIMBAL_MANAGER_STATUS,
    MAVLINK_MSG_ID_GLOBAL_POSITION_INT as GLOBAL_POSITION_INT,
    MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN as GPS_GLOBAL_ORIGIN,
    MAVLINK_MSG_ID_GPS_RAW_INT as GPS_RAW_INT,
    MAVLINK_MSG_ID_HEARTBEAT as HEARTBEAT,
    MAVLINK_MSG_ID_HIGHRES_IMU as HIGHRES_IMU,
    MAVLINK_MSG_ID_HOME_POSITION as HOME_POSITION,
    MAVLINK_MSG_ID_LOCAL_POSITION_NED as LOCAL_POSITION_NED,
    MAVLINK_MSG_ID_MISSION_CURRENT as MISSION_CURRENT,
    MAVLINK_MSG_ID_OBSTACLE_DISTANCE as OBSTACLE_DISTANCE,
    MAVLINK_MSG_ID_ODOMETRY as ODOMETRY,
    MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS as ORBIT_EXECUTION_STATUS,
    MAVLINK_MSG_ID_SCALED_PRESSURE as SCALED_PRESSURE,
    MAVLINK_MSG_ID_SYS_STATUS as SYS_STATUS,
    MAVLINK_MSG_ID_SYSTEM_TIME as SYSTEM_TIME,
    MAVLINK_MSG_ID_VFR_HUD as VFR_HUD,
)

from d3arc.angles import wrap_rad

from ..control.mathutil import ned_to_body, quat_from_euler
from ..sensors.lidar import SCAN_STEP_DEG
from . import flavour as F
from . import mission as M
from .gimbal_protocol import GIMBAL_DEVICE_ID

NAN = math.nan
UINT16_MAX = 65535
INT16_MAX = 32767

MAX_STREAM_HZ = 50.0     # telemetry runs at 50 Hz of simulated time: no stream can be faster

# The order is the order in which messages due on the same tick go out: keep it.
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
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (GPS_RAW_INT, SCALED_PRESSURE),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT),
    mavlink.MAV_DATA_STREAM_POSITION: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (ATTITUDE, ATTITUDE_QUATERNION),
    mavlink.MAV_DATA_STREAM_EXTRA2: (VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (BATTERY_STATUS, SYSTEM_TIME, DISTANCE_SENSOR, EXTENDED_SYS_STATE,
                                     GIMBAL_DEVICE_ATTITUDE_STATUS, HOME_POSITION, OBSTACLE_DISTANCE),
}
# Sent when asked (REQUEST_MESSAGE), never streamed: SET_MESSAGE_INTERVAL refuses them.
ON_REQUEST_ONLY = (AUTOPILOT_VERSION, GIMBAL_MANAGER_INFORMATION, GIMBAL_DEVICE_INFORMATION, GPS_GLOBAL_ORIGIN)

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS |
           mavlink.MAV_SYS_STATUS_SENSOR_BATTERY | mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY |
           mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
# Pitch and yaw axes, each with follow and lock; yaw in the earth frame.
GIMBAL_CAPS = (mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_FOLLOW |
               mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS |
               mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW | mavlink.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK |
               mavlink.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME)

# The geomagnetic field at the world's origin (47.4 N, 8.55 E): 0.48 gauss, inclination 63 deg,
# declination 3 deg east (WMM, rounded), NED.
EARTH_FIELD_NED_GAUSS = (0.2176, 0.0114, 0.4277)

_OBSTACLE_SLOTS = 72     # OBSTACLE_DISTANCE's distances[]; the scan's rays fill the first


def _baro(amsl_m: float) -> tuple[float, float, float]:
    """(pressure hPa, temperature degC, pressure altitude m) of the ISA atmosphere at ``amsl_m``."""
    press = 1013.25 * (1.0 - 2.25577e-5 * amsl_m) ** 5.25588
    return press, 15.0 - 0.0065 * amsl_m, amsl_m


class Telemetry:
    """One vehicle's outgoing messages, each packed through the endpoint's ``mav``."""

    def __init__(self, ep):
        self.ep = ep
        self.v = ep.v
        self.mav = ep.mav
        self.last_heartbeat_wall = time.monotonic()
        self._last_hb_fields: dict | None = None   # what the last streamed HEARTBEAT said (keepalive repeats it)
        self._layout = None
        # Message id -> its sender: every message the vehicle can stream or send on request.
        self.senders = {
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

    # -- heartbeat and status --------------------------------------------------------------------
    def send_heartbeat(self, repeat: bool = False) -> None:
        """The vehicle's HEARTBEAT; ``repeat``: what the last streamed one said (the present state only
        before the first), for the endpoint's keepalive."""
        self.last_heartbeat_wall = time.monotonic()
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
            voltage_battery=min(UINT16_MAX - 1, int(b.voltage_v * 1000)),
            current_battery=min(INT16_MAX, int(b.current_a * 100)),
            battery_remaining=int(round(b.remaining * 100)), drop_rate_comm=0, errors_comm=0,
            errors_count1=0, errors_count2=0, errors_count3=0, errors_count4=0,
            onboard_control_sensors_present_extended=0, onboard_control_sensors_enabled_extended=0,
            onboard_control_sensors_health_extended=0)

    def send_system_time(self) -> None:
        self.mav.system_time_send(time_unix_usec=self.ep.unix_usec(), time_boot_ms=self.ep.boot_ms())

    def send_extended_sys_state(self) -> None:
        self.mav.extended_sys_state_send(vtol_state=mavlink.MAV_VTOL_STATE_UNDEFINED,
                                         landed_state=self.v.commander.landed_state)

    def send_statustext(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity=severity, text=text[:50].encode("ascii", "replace"), id=0, chunk_seq=0)

    def send_autopilot_version(self) -> None:
        v = self.v
        self.mav.autopilot_version_send(
            capabilities=v.flavour.capabilities, flight_sw_version=v.flavour.flight_sw_version,
            middleware_sw_version=0, os_sw_version=0, board_version=0,
            flight_custom_version=list(self.ep.git_hash), middleware_custom_version=[0] * 8,
            os_custom_version=[0] * 8, vendor_id=0x26AC, product_id=0x0011, uid=self.ep.uid, uid2=list(self.ep.uid2))

    # -- position and attitude -------------------------------------------------------------------
    def send_gps_raw(self) -> None:
        v = self.v
        s = v.body.state
        ok = v.commander.gps_ok
        lat, lon, alt = v.geo.to_geodetic(s.x, s.y, s.z)
        vel = math.hypot(s.vx, s.vy)
        cog = int(math.degrees(math.atan2(s.vx, s.vy)) % 360.0 * 100) if vel > 0.2 else UINT16_MAX
        self.mav.gps_raw_int_send(
            time_usec=int(v.t * 1e6), fix_type=mavlink.GPS_FIX_TYPE_3D_FIX if ok else mavlink.GPS_FIX_TYPE_NO_GPS,
            lat=int(lat * 1e7) if ok else 0,
            lon=int(lon * 1e7) if ok else 0, alt=int(alt * 1000) if ok else 0, eph=80, epv=120,
            vel=min(UINT16_MAX - 1, int(vel * 100)), cog=cog, satellites_visible=14 if ok else 0,
            alt_ellipsoid=int((alt + 48.0) * 1000), h_acc=400, v_acc=600, vel_acc=200, hdg_acc=0, yaw=0)

    def send_attitude(self) -> None:
        s = self.v.body.state
        self.mav.attitude_send(time_boot_ms=self.ep.boot_ms(), roll=s.roll, pitch=s.pitch, yaw=wrap_rad(s.yaw),
                               rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r)

    def send_attitude_q(self) -> None:
        s = self.v.body.state
        q = quat_from_euler(s.roll, s.pitch, s.yaw)
        self.mav.attitude_quaternion_send(time_boot_ms=self.ep.boot_ms(), q1=q[0], q2=q[1], q3=q[2], q4=q[3],
                                          rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r, repr_offset_q=[0, 0, 0, 0])

    def send_local_position(self) -> None:
        v = self.v
        s = v.body.state
        n, e, d = v.world_to_local(s.x, s.y, s.z - v.qp.gear_height_m)
        self.mav.local_position_ned_send(time_boot_ms=self.ep.boot_ms(), x=n, y=e, z=d, vx=s.vy, vy=s.vx, vz=-s.vz)

    def send_odometry(self) -> None:
        """The estimator's odometry as PX4 sends it: pose in LOCAL_NED, velocity and rates in BODY_FRD;
        covariances unknown (NaN first elements)."""
        v = self.v
        s = v.body.state
        n, e, d = v.world_to_local(s.x, s.y, s.z - v.qp.gear_height_m)
        bx, by, bz = ned_to_body(s.roll, s.pitch, s.yaw, s.vy, s.vx, -s.vz)
        unknown = [NAN] + [0.0] * 20
        self.mav.odometry_send(time_usec=int(v.t * 1e6), frame_id=mavlink.MAV_FRAME_LOCAL_NED,
                               child_frame_id=mavlink.MAV_FRAME_BODY_FRD, x=n, y=e, z=d,
                               q=list(quat_from_euler(s.roll, s.pitch, s.yaw)), vx=bx, vy=by, vz=bz,
                               rollspeed=s.p, pitchspeed=s.q, yawspeed=s.r, pose_covariance=unknown,
                               velocity_covariance=unknown, reset_counter=0,
                               estimator_type=mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, quality=100)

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

    def send_scaled_pressure(self) -> None:
        press, temp, _ = _baro(self.v.geo.alt0_m + self.v.body.state.z)
        self.mav.scaled_pressure_send(time_boot_ms=self.ep.boot_ms(), press_abs=press, press_diff=0.0,
                                      temperature=int(round(temp * 100)), temperature_press_diff=0)

    def send_global_position(self) -> None:
        v = self.v
        s = v.body.state
        lat, lon, alt = v.geo.to_geodetic(s.x, s.y, s.z - v.qp.gear_height_m)
        rel = (s.z - v.qp.gear_height_m) - v.home[2]
        hdg = int(math.degrees(s.yaw) % 360.0 * 100) % 36000
        self.mav.global_position_int_send(
            time_boot_ms=self.ep.boot_ms(), lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)),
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

    # -- battery ---------------------------------------------------------------------------------
    def send_battery(self) -> None:
        v = self.v
        b = v.battery
        cells = v.qp.battery_cells
        cell_mv = min(UINT16_MAX - 1, int(b.voltage_v / cells * 1000))
        volts = [cell_mv] * cells + [UINT16_MAX] * (10 - cells)
        low, crit, emerg = v.battery_thresholds()
        state = (mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY if b.remaining <= emerg else
                 mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL if b.remaining <= crit else
                 mavlink.MAV_BATTERY_CHARGE_STATE_LOW if b.remaining <= low else mavlink.MAV_BATTERY_CHARGE_STATE_OK)
        remaining_s = int(b.remaining * v.battery_capacity_mah() * 3.6 / max(b.current_a, 0.1))
        self.mav.battery_status_send(
            id=0, battery_function=mavlink.MAV_BATTERY_FUNCTION_ALL, type=mavlink.MAV_BATTERY_TYPE_LIPO,
            temperature=INT16_MAX, voltages=volts, current_battery=min(INT16_MAX, int(b.current_a * 100)),
            current_consumed=int(b.consumed_mah), energy_consumed=-1, battery_remaining=int(round(b.remaining * 100)),
            time_remaining=remaining_s, charge_state=state, voltages_ext=[0, 0, 0, 0], mode=0, fault_bitmask=0)

    # -- mission and orbit -----------------------------------------------------------------------
    def send_mission_current(self) -> None:
        v = self.v
        n = len(v.mission.items(M.MISSION))
        running = v.commander.mode == F.MISSION
        state = (mavlink.MISSION_STATE_NO_MISSION if n == 0 else
                 mavlink.MISSION_STATE_COMPLETE if v.navigator.mission_finished() else
                 mavlink.MISSION_STATE_ACTIVE if running else mavlink.MISSION_STATE_NOT_STARTED)
        # mission_mode: 1 in mission mode, 0 unknown (the message set names no enum for it)
        self.mav.mission_current_send(seq=min(v.mission.current, max(n - 1, 0)), total=n, mission_state=state,
                                      mission_mode=1 if running else 0)

    def send_mission_reached(self, seq: int) -> None:
        self.mav.mission_item_reached_send(seq=seq)

    def send_orbit_status(self) -> None:
        """The orbit under way (QGroundControl draws it from this); nothing outside ORBIT mode."""
        v = self.v
        if v.commander.mode != F.ORBIT:
            return
        nav = v.navigator
        (cx, cy), z = nav.orbit_center, nav.orbit_z
        lat, lon, alt = v.geo.to_geodetic(cx, cy, z)
        self.mav.orbit_execution_status_send(time_usec=int(v.t * 1e6), radius=nav.orbit_radius,
                                             frame=mavlink.MAV_FRAME_GLOBAL,
                                             x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt)

    # -- distance sensors ------------------------------------------------------------------------
    def _sensor_layout(self, n: int):
        """Per-sensor body quaternions and horizontal field of view (each LiDAR reads the nearest thing
        in its sector): fixed in the body frame, so computed once per sensor count."""
        lay = self._layout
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
        ms = self.ep.boot_ms()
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
        dist += [UINT16_MAX] * (_OBSTACLE_SLOTS - len(dist))
        self.mav.obstacle_distance_send(time_usec=int(v.t * 1e6), sensor_type=mavlink.MAV_DISTANCE_SENSOR_LASER,
                                        distances=dist, increment=int(SCAN_STEP_DEG), min_distance=10,
                                        max_distance=max_cm, increment_f=SCAN_STEP_DEG, angle_offset=0.0,
                                        frame=mavlink.MAV_FRAME_BODY_FRD)

    # -- gimbal ----------------------------------------------------------------------------------
    def send_gimbal_manager_info(self) -> None:
        if not self.v.has_mount:
            return
        g = self.v.gimbal
        self.mav.gimbal_manager_information_send(
            time_boot_ms=self.ep.boot_ms(), cap_flags=GIMBAL_CAPS, gimbal_device_id=GIMBAL_DEVICE_ID,
            roll_min=0.0, roll_max=0.0, pitch_min=math.radians(g.PITCH_MIN), pitch_max=math.radians(g.PITCH_MAX),
            yaw_min=math.radians(g.YAW_MIN), yaw_max=math.radians(g.YAW_MAX))

    def send_gimbal_device_info(self) -> None:
        if not self.v.has_mount:
            return
        g = self.v.gimbal
        self.mav.gimbal_device_information_send(
            time_boot_ms=self.ep.boot_ms(), vendor_name=b"D3ARC", model_name=b"sim 2-axis gimbal", custom_name=b"",
            firmware_version=1, hardware_version=1, uid=self.ep.uid, cap_flags=GIMBAL_CAPS & 0xFFFF,
            custom_cap_flags=0, roll_min=0.0, roll_max=0.0, pitch_min=math.radians(g.PITCH_MIN),
            pitch_max=math.radians(g.PITCH_MAX), yaw_min=math.radians(g.YAW_MIN), yaw_max=math.radians(g.YAW_MAX),
            gimbal_device_id=GIMBAL_DEVICE_ID, cap_flags2=0)

    def send_gimbal_manager_status(self) -> None:
        if not self.v.has_mount:
            return
        g = self.v.gimbal
        self.mav.gimbal_manager_status_send(
            time_boot_ms=self.ep.boot_ms(), flags=g.device_flags(), gimbal_device_id=GIMBAL_DEVICE_ID,
            primary_control_sysid=g.primary[0], primary_control_compid=g.primary[1],
            secondary_control_sysid=g.secondary[0], secondary_control_compid=g.secondary[1])

    def send_gimbal_attitude(self) -> None:
        if not self.v.has_mount:
            return
        g = self.v.gimbal
        q = g.quaternion()
        self.mav.gimbal_device_attitude_status_send(
            target_system=0, target_component=0, time_boot_ms=self.ep.boot_ms(), flags=g.device_flags(), q=list(q),
            angular_velocity_x=0.0, angular_velocity_y=math.radians(g.rate_pitch),
            angular_velocity_z=math.radians(g.rate_yaw), failure_flags=0, delta_yaw=math.radians(g.yaw_rel),
            delta_yaw_velocity=math.radians(g.rate_yaw), gimbal_device_id=GIMBAL_DEVICE_ID)
