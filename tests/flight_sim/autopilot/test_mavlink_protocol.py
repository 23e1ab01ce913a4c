"""The PX4-flavour wire, spoken with pymavlink: identity, parameters, commands and acks, streams,
missions and AUTO, gimbal v2, distance sensors, battery, geofence, crash, offboard failsafe, tlog."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..conftest import FlatWorld
from ..harness import (PX4_AUTO, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_OFFBOARD, PX4_POSCTL, PX4_POSCTL_ORBIT,
                       Client, connected_sim, running_sim, streaming, wait_until)

PORT = 25540


@pytest.fixture
def px4(tmp_path):
    with connected_sim(FlatWorld(0.0), PORT, n=2, speed=5.0, tlog_dir=tmp_path) as sim_and_client:
        yield sim_and_client


def _airborne(sim, c, alt=5.0):
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    c.drain()
    c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", alt, mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] - v.home[2] > alt - 0.7, 20, "takeoff")
    return v


def _offboard_here(c, v, yaw: float = 0.0) -> None:
    """A few position setpoints where the vehicle is (OFFBOARD wants a setpoint stream first), then OFFBOARD."""
    n, e, d = v.world_to_local(*v.position())
    for _ in range(5):
        c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 2552, n, e, d,
                                                 0, 0, 0, 0, 0, 0, yaw, 0)
    assert c.set_mode(PX4_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED


def test_heartbeat_identity_and_unique_uid(px4):
    sim, c = px4
    hb = c.wait("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1)
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == (PX4_AUTO << 16) | (PX4_AUTO_LOITER << 24)        # AUTO.LOITER (Hold)
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                            0, 0, 0, 0, 0, 0)
    av1 = c.wait("AUTOPILOT_VERSION", 3)
    caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
    assert av1.capabilities & caps == caps
    # nothing it does not serve: MAVFTP is NAKed, and no reserved bits
    absent = (mavlink.MAV_PROTOCOL_CAPABILITY_FTP | mavlink.MAV_PROTOCOL_CAPABILITY_RESERVED2
              | mavlink.MAV_PROTOCOL_CAPABILITY_RESERVED3 | mavlink.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION)
    assert not av1.capabilities & absent
    uids = {ep.uid for ep in sim.endpoints}
    assert len(uids) == 2 and av1.uid in uids
    # the 18-byte hardware uid: non-zero and one per vehicle; the firmware's git hash filled
    uid2s = {bytes(ep.uid2) for ep in sim.endpoints}
    assert len(uid2s) == 2 and bytes(av1.uid2) in uid2s and all(any(u) for u in uid2s)
    assert len(av1.flight_custom_version) == 8 and any(av1.flight_custom_version)


def test_full_parameter_list_and_bytewise_ints(px4):
    sim, c = px4
    n = len(sim.vehicles[0].params.names)
    c.drain()
    c.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < n:
        m = c.wait("PARAM_VALUE", 5)
        assert m.param_count == n
        got[m.param_index] = m
    by_name = {m.param_id: m for m in got.values()}
    assert "MIS_TAKEOFF_ALT" in by_name and "SYS_AUTOSTART" in by_name
    sa = by_name["SYS_AUTOSTART"]
    assert sa.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sa.param_value))[0] == 4001
    # set an INT32 bytewise, read it back
    c.drain()
    c.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", 7.5, mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "COM_DISARM_PRFLT")
    wire = struct.unpack("<f", struct.pack("<i", 3))[0]
    c.drain()
    c.mav.param_set_send(1, 1, b"GF_ACTION", wire, mavlink.MAV_PARAM_TYPE_INT32)
    v = c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "GF_ACTION")
    assert struct.unpack("<i", struct.pack("<f", v.param_value))[0] == 3
    assert sim.vehicles[0].params["GF_ACTION"] == 3
    c.drain()
    c.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    assert c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "MPC_XY_CRUISE").param_value == pytest.approx(5.0)


def test_commands_in_the_wrong_state(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    assert c.command(4242) == mavlink.MAV_RESULT_UNSUPPORTED                    # no such command
    assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                     47.3978, 8.5456, 520) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED    # reposition disarmed
    assert c.set_mode(PX4_OFFBOARD) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED   # without a setpoint stream
    assert c.set_mode(99) == mavlink.MAV_RESULT_DENIED                          # no such mode
    v = _airborne(sim, c, 4.0)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_DENIED   # in the air, no force
    assert v.commander.armed


def test_message_interval_request_ping_timesync(px4):
    sim, c = px4
    interval, attitude = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert c.command(interval, attitude, 1e6 / 2) == mavlink.MAV_RESULT_ACCEPTED   # ATTITUDE at 2 Hz of simulated time
    assert sim.endpoints[0].streams[attitude][0] == pytest.approx(0.5)
    assert c.command(interval, attitude, -1) == mavlink.MAV_RESULT_ACCEPTED
    assert attitude not in sim.endpoints[0].streams
    assert c.command(interval, 9999, 1000) == mavlink.MAV_RESULT_UNSUPPORTED       # no such message
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                            0, 0, 0, 0, 0, 0)
    c.wait("HOME_POSITION", 3)
    c.mav.ping_send(123456, 7, 0, 0)
    p = c.wait("PING", 3, lambda m: m.get_srcSystem() == 1)
    assert (p.seq, p.time_usec, p.target_system) == (7, 123456, 255)
    c.mav.timesync_send(0, 987654321)
    ts = c.wait("TIMESYNC", 3, lambda m: m.ts1 == 987654321)
    assert ts.tc1 > 0


def test_sim_clock_in_time_fields(px4):
    sim, c = px4
    a = c.wait("ATTITUDE", 3)
    assert abs(a.time_boot_ms / 1000.0 - sim.t) < 1.0
    st = c.wait("SYSTEM_TIME", 3)
    assert abs((st.time_unix_usec / 1e6 - sim.epoch_unix) - st.time_boot_ms / 1000.0) < 0.05


def test_telemetry_streams_present(px4):
    sim, c = px4
    for t in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "EXTENDED_SYS_STATE",
              "BATTERY_STATUS", "GPS_RAW_INT", "SYS_STATUS", "DISTANCE_SENSOR", "OBSTACLE_DISTANCE",
              "GIMBAL_DEVICE_ATTITUDE_STATUS", "GIMBAL_MANAGER_STATUS", "VFR_HUD"):
        c.wait(t, 4)
    ss = c.wait("SYS_STATUS", 3, lambda m: m.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    b = c.wait("BATTERY_STATUS", 3)
    assert 95 <= b.battery_remaining <= 100 and b.voltages[0] > 4000
    ds = [c.wait("DISTANCE_SENSOR", 3) for _ in range(14)]
    assert {d.id for d in ds} == set(range(7))       # six LiDARs, then the downward sensor
    assert all(d.max_distance == 4000 for d in ds)
    down = [d for d in ds if d.id == 6]
    assert all(d.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270 for d in down)
    # Standing on the ground: the body's centre is a few decimetres above it.
    assert all(10 <= d.current_distance < 100 for d in down)
    gp = c.wait("GLOBAL_POSITION_INT", 3, fresh=True)
    lat, lon, _ = sim.vehicles[0].geo.to_geodetic(*sim.vehicles[0].position())
    assert abs(gp.lat / 1e7 - lat) < 1e-6 and abs(gp.lon / 1e7 - lon) < 1e-6


def test_odometry_imu_and_barometer(px4):
    """ODOMETRY, HIGHRES_IMU and SCALED_PRESSURE, as PX4 streams them on the onboard link (MAVSDK's
    telemetry odometry / imu / scaled_pressure wait for them): at rest the accelerometer reads -g on the
    body's z axis and the barometer the standard atmosphere at the vehicle's altitude; flying east
    facing north, the odometry's body velocity is to the right (y) and its pose the local NED one."""
    sim, c = px4
    v = sim.vehicles[0]
    imu = c.wait("HIGHRES_IMU", 4, lambda m: m.time_usec > 1e6)    # the gear has settled (it starts 4 mm up)
    assert abs(imu.zacc + 9.81) < 0.05 and abs(imu.xacc) < 0.05 and abs(imu.yacc) < 0.05
    assert imu.fields_updated == 0x1FFF and 0.4 < math.sqrt(imu.xmag ** 2 + imu.ymag ** 2 + imu.zmag ** 2) < 0.55
    amsl = v.geo.alt0_m + v.position()[2]
    baro = c.wait("SCALED_PRESSURE", 4)
    assert abs(baro.press_abs - 1013.25 * (1 - 2.25577e-5 * amsl) ** 5.25588) < 0.5
    assert abs(imu.pressure_alt - amsl) < 1.0
    v = _airborne(sim, c, alt=6.0)
    _offboard_here(c, v)
    with streaming(lambda: c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                                    0b100111000111, 0, 0, 0,
                                                                    0.0, 2.0, 0.0, 0, 0, 0, 0.0, 0)):
        wait_until(lambda: abs(v.body.state.vx - 2.0) < 0.1 and math.cos(v.body.state.yaw) > 0.999, 15, "east")
        odo = c.wait("ODOMETRY", 3, fresh=True)
        lp = c.wait("LOCAL_POSITION_NED", 3, fresh=True)
    assert (odo.frame_id, odo.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD)
    assert abs(odo.vy - 2.0) < 0.2 and abs(odo.vx) < 0.3
    assert math.dist((odo.x, odo.y, odo.z), (lp.x, lp.y, lp.z)) < 1.0
    assert abs(odo.q[0]) > 0.99 and math.isnan(odo.pose_covariance[0])


def test_mission_upload_download_clear_and_auto(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    geo = v.geo
    hx, hy, _ = v.home
    wps = [(hx + 15, hy), (hx + 15, hy + 15)]
    items = []
    for i, (x, y) in enumerate(wps):
        lat, lon, _ = geo.to_geodetic(x, y, 0)
        items.append((i, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 1.0, 0.0,
                      math.nan, int(lat * 1e7), int(lon * 1e7), 8.0))
    assert c.upload_mission(items) == mavlink.MAV_MISSION_ACCEPTED
    # download
    c.drain()
    c.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert c.wait("MISSION_COUNT", 3).count == 2
    c.mav.mission_request_int_send(1, 1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    it = c.wait("MISSION_ITEM_INT", 3)
    assert (it.seq, it.x, it.y, it.z) == (1, items[1][7], items[1][8], 8.0)
    c.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION)
    # fence and rally lists, as QGroundControl asks at connect: empty but answered
    for mt in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        c.drain()
        c.mav.mission_request_list_send(1, 1, mt)
        assert c.wait("MISSION_COUNT", 3, lambda m: m.mission_type == mt).count == 0
    # AUTO from the ground: arm, mission mode, visits both waypoints
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.set_mode(PX4_AUTO, PX4_AUTO_MISSION) == mavlink.MAV_RESULT_ACCEPTED
    reached = set()
    while len(reached) < 2:
        reached.add(c.wait("MISSION_ITEM_REACHED", 40).seq)
    x, y, z = v.position()
    assert math.hypot(x - wps[1][0], y - wps[1][1]) < 2.5 and abs(z - v.home[2] - 8.0) < 1.0
    # clear
    c.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert c.wait("MISSION_ACK", 3).type == mavlink.MAV_MISSION_ACCEPTED
    assert v.mission.items(0) == []


def test_every_mission_item_done_is_reported_and_a_mission_ending_in_rtl_is_complete(px4):
    """PX4 says MISSION_ITEM_REACHED for each item it completes, DO commands included (MAVSDK puts a
    DO_CHANGE_SPEED after every waypoint with a speed and calls the mission finished once the last
    item is reached), none for the NAV_RTL that hands over, and MISSION_CURRENT's state is COMPLETE
    from then on, in RTL."""
    sim, c = px4
    v = _airborne(sim, c, alt=6.0)
    geo, (hx, hy, _) = v.geo, v.home
    lat1, lon1, _ = geo.to_geodetic(hx + 12, hy, 0)
    lat2, lon2, _ = geo.to_geodetic(hx + 12, hy + 12, 0)
    frame, mission = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_MISSION
    wp = mavlink.MAV_CMD_NAV_WAYPOINT
    items = [(0, frame, wp, 0.0, 2.0, 0.0, math.nan, int(lat1 * 1e7), int(lon1 * 1e7), 6.0),
             (1, mission, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 4.0, -1.0, 0.0, 0, 0, math.nan),
             (2, frame, wp, 0.0, 2.0, 0.0, math.nan, int(lat2 * 1e7), int(lon2 * 1e7), 6.0),
             (3, mission, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)]
    assert c.upload_mission(items) == mavlink.MAV_MISSION_ACCEPTED
    assert c.set_mode(PX4_AUTO, PX4_AUTO_MISSION) == mavlink.MAV_RESULT_ACCEPTED
    reached = []
    while len(reached) < 3:
        reached.append(c.wait("MISSION_ITEM_REACHED", 40).seq)
    assert reached == [0, 1, 2]
    assert v.navigator.speed == 4.0
    complete = mavlink.MISSION_STATE_COMPLETE
    done = c.wait("MISSION_CURRENT", 10, lambda m: m.mission_state == complete)
    assert done.total == 4
    wait_until(lambda: v.commander.mode == "RTL", 5, "RTL")
    c.wait("MISSION_CURRENT", 5, lambda m: m.mission_state == complete, fresh=True)   # still complete, in RTL
    assert c.m.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=1.0) is None


def test_reposition_takes_its_heading_in_radians_as_px4_does(px4):
    """DO_REPOSITION's param4 is the heading in radians in PX4 (and in what MAVSDK's goto_location
    sends), although the message set says degrees."""
    sim, c = px4
    v = _airborne(sim, c)
    lat, lon, _ = v.geo.to_geodetic(v.home[0] + 4, v.home[1] + 4, 0)
    assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.pi / 2,
                     lat, lon, v.geo.alt0_m + v.home[2] + 5.0) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: abs(math.degrees(v.body.state.yaw) - 90.0) < 2.0, 20, "heading 90 deg")


def test_orbit_circles_at_its_radius_facing_the_centre(px4):
    """MAV_CMD_DO_ORBIT as PX4 flies it: refused on the ground; in the air the vehicle goes onto the
    circle round the centre (NaN: where it is), clockwise for a positive radius, at the orbit's speed,
    nose to the centre, in PX4's orbit mode (main POSCTL, sub ORBIT); a new DO_ORBIT changes it."""
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    orbit = mavlink.MAV_CMD_DO_ORBIT
    assert c.command(orbit, 10.0, 2.0, 0, *[math.nan] * 4) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # on the ground
    v = _airborne(sim, c, alt=8.0)
    cx, cy, cz = v.position()
    assert c.command(orbit, 10.0, 2.0, 0, *[math.nan] * 4) == mavlink.MAV_RESULT_ACCEPTED
    hb = c.wait("HEARTBEAT", 3, fresh=True)
    assert hb.custom_mode == (PX4_POSCTL << 16) | (PX4_POSCTL_ORBIT << 24)
    status = c.wait("ORBIT_EXECUTION_STATUS", 3)
    lat, lon, alt = v.geo.to_geodetic(cx, cy, cz)
    assert status.radius == 10.0 and abs(status.x - lat * 1e7) < 50 and abs(status.y - lon * 1e7) < 50
    assert abs(status.z - alt) < 0.5     # the altitude where the vehicle was when the command came

    def on_circle():
        x, y, _ = v.position()
        return abs(math.hypot(x - cx, y - cy) - 10.0) < 0.5

    wait_until(on_circle, 30, "onto the circle")
    t_on = v.t
    wait_until(lambda: v.t > t_on + 4.0, 10, "settling on the circle")
    angles = []
    for _ in range(3):
        x, y, z = v.position()
        assert abs(math.hypot(x - cx, y - cy) - 10.0) < 0.7 and abs(z - cz) < 0.5
        s = v.body.state
        assert abs(math.hypot(s.vx, s.vy) - 2.0) < 0.3
        to_centre = math.atan2(cx - x, cy - y)
        assert abs((s.yaw - to_centre + math.pi) % (2 * math.pi) - math.pi) < math.radians(8)
        angles.append(math.atan2(y - cy, x - cx))
        t0 = v.t
        wait_until(lambda: v.t > t0 + 1.0, 5, "a second")
    assert all((b - a + math.pi) % (2 * math.pi) - math.pi < 0 for a, b in zip(angles, angles[1:]))  # clockwise
    assert c.command(orbit, 10.0, 0.0, 0, *[math.nan] * 4) == mavlink.MAV_RESULT_ACCEPTED      # speed 0: stops
    wait_until(lambda: math.hypot(v.body.state.vx, v.body.state.vy) < 0.2, 15, "orbit at speed 0")
    assert c.command(orbit, 0.2, 2.0) == mavlink.MAV_RESULT_DENIED                             # radius below 1 m
    assert c.set_mode(PX4_AUTO, PX4_AUTO_LOITER) == mavlink.MAV_RESULT_ACCEPTED                # HOLD: no orbit status
    c.drain()
    assert c.m.recv_match(type="ORBIT_EXECUTION_STATUS", blocking=True, timeout=1.0) is None


def test_mission_outside_fence_is_refused(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    lat, lon, _ = v.geo.to_geodetic(-50.0, 20.0, 0.0)      # west of the world box
    c.drain()
    c.mav.mission_count_send(1, 1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    c.wait("MISSION_REQUEST_INT", 3)
    c.mav.mission_item_int_send(1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                0, 2, 0, math.nan, int(lat * 1e7), int(lon * 1e7), 10, mavlink.MAV_MISSION_TYPE_MISSION)
    assert c.wait("MISSION_ACK", 3).type == mavlink.MAV_MISSION_ACCEPTED
    assert c.command(mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_DENIED


def test_gimbal_v2(px4):
    sim, c = px4
    v = sim.vehicles[0]
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION,
                            0, 0, 0, 0, 0, 0)
    info = c.wait("GIMBAL_MANAGER_INFORMATION", 3)
    assert info.gimbal_device_id == 1 and info.pitch_min == pytest.approx(-math.pi / 2)
    c.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION,
                            0, 0, 0, 0, 0, 0)
    assert c.wait("GIMBAL_DEVICE_INFORMATION", 3).gimbal_device_id == 1
    configure, pitchyaw = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
    assert c.command(configure, -2, -2, -1, -1, 0, 0, 1) == mavlink.MAV_RESULT_ACCEPTED          # take primary control
    st = c.wait("GIMBAL_MANAGER_STATUS", 3, lambda m: m.primary_control_sysid == 255)
    assert st.primary_control_compid == 190
    assert c.command(pitchyaw, -60, 30, math.nan, math.nan, 0, 0, 1) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: abs(v.gimbal.pitch + 60) < 0.5 and abs(v.gimbal.yaw_rel - 30) < 0.5, 5, "slew")
    att = c.wait("GIMBAL_DEVICE_ATTITUDE_STATUS", 3, fresh=True)
    from flight_sim.control.mathutil import euler_from_quat
    _, pitch, yaw = euler_from_quat(tuple(att.q))
    assert math.degrees(pitch) == pytest.approx(-60, abs=1) and math.degrees(yaw) == pytest.approx(30, abs=1)
    # tilt is clamped to 0..-90, slewed at the rate limit
    assert c.command(pitchyaw, -150, 0, math.nan, math.nan, 0, 0, 1) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: abs(v.gimbal.pitch + 90) < 0.5, 5, "clamp")
    # another sysid is not primary: denied
    # a second GCS speaking to the vehicle's listen port from its own port: answered there
    other = Client(0, sysid=42, url=f"udpout:127.0.0.1:{PORT + 40}")
    try:
        other.mav.command_long_send(1, 1, pitchyaw, 0, -10, 0, math.nan, math.nan, 0, 0, 1)
        assert other.wait("COMMAND_ACK", 3, lambda a: a.command == pitchyaw).result == mavlink.MAV_RESULT_DENIED
    finally:
        other.close()
    # stream-mode attitude setpoint with yaw lock
    from flight_sim.control.mathutil import quat_from_euler
    q = quat_from_euler(0, math.radians(-20), math.radians(90))
    c.mav.gimbal_manager_set_attitude_send(1, 1, mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 1, list(q),
                                           math.nan, math.nan, math.nan)
    wait_until(lambda: abs(v.gimbal.pitch + 20) < 0.5 and v.gimbal.yaw_lock, 5, "set_attitude")


def test_offboard_loss_fails_safe_to_hold_then_land(px4):
    sim, c = px4
    v = _airborne(sim, c, 5.0)
    for _ in range(5):
        c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 2552, 2.0, 0.0, -5.0,
                                                 0, 0, 0, 0, 0, 0, 0, 0)
    assert c.set_mode(PX4_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    assert v.commander.mode == "OFFBOARD"
    # stop streaming: hold after COM_OF_LOSS_T of wall time, then land
    wait_until(lambda: v.commander.mode == "HOLD", 3, "failsafe hold")
    wait_until(lambda: v.commander.mode == "LAND", 10, "failsafe land")


def test_geofence_holds_at_the_world_box(px4):
    sim, c = px4
    v = _airborne(sim, c, 5.0)
    n, e, _ = v.world_to_local(*v.position())
    # stream a velocity setpoint west, towards x = 0 (the world's western wall)
    with streaming(lambda: c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                                    0b110111000111, 0, 0, 0, 0.0, -5.0,
                                                                    0.0, 0, 0, 0, 0, 0)):
        wait_until(lambda: v.commander.mode == "OFFBOARD" or c.set_mode(PX4_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED,
                   3, "offboard")
        wait_until(lambda: v.commander.failsafe == "geofence", 30, "fence")
    x, y, z = v.position()
    assert v.commander.mode == "HOLD" and x > -0.5


def test_battery_exhaustion_lands(px4):
    sim, c = px4
    v = _airborne(sim, c, 5.0)
    v.battery.remaining = 0.052
    wait_until(lambda: v.commander.mode == "LAND", 8, "emergency land")
    wait_until(lambda: not v.commander.armed, 30, "landed and disarmed")
    assert any("Emergency battery" in t for _, t in v.statustexts)


def test_tlog_opens_in_pymavlink(px4, tmp_path):
    sim, c = px4
    c.wait("GLOBAL_POSITION_INT", 3)
    for ep in sim.endpoints:
        ep.tlog.flush()
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tmp_path / "vehicle1.tlog"))
    types, stamps = set(), []
    while True:
        m = log.recv_match()
        if m is None:
            break
        types.add(m.get_type())
        stamps.append(m._timestamp)
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= types
    assert stamps == sorted(stamps) and stamps[0] >= sim.epoch_unix - 1


def test_terrain_collision_is_a_crash_that_stays(tmp_path):
    world = FlatWorld(0.0, base=(40.0, 40.0), cliff_x=70.0, cliff_height=30.0)
    with running_sim(world, PORT + 200, n=1, speed=5.0) as sim:
        c = Client(PORT + 200)
        try:
            c.wait("HEARTBEAT", 5)
            v = _airborne(sim, c, 8.0)
            lat, lon, _ = v.geo.to_geodetic(100.0, 40.0, 0.0)
            # reposition east, through the cliff face at x = 70 m, 8 m up a 30 m cliff
            assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                             math.nan, lat, lon, v.geo.alt0_m + 8.0) == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: v.commander.crashed, 30, "crash")
            assert any(sev == mavlink.MAV_SEVERITY_EMERGENCY and "Crash" in t for sev, t in v.statustexts)
            hb = c.wait("HEARTBEAT", 3, fresh=True)
            assert hb.system_status == mavlink.MAV_STATE_EMERGENCY
            assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED   # stays crashed
            x, y, z = v.position()
            sim_z = z
            wait_until(lambda: True, 1)
            assert abs(v.position()[2] - sim_z) < 0.05 and x < 72.0
        finally:
            c.close()


def test_flight_termination_falls_and_crashes(px4):
    sim, c = px4
    v = _airborne(sim, c, 10.0)
    assert c.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.crashed, 15, "impact")
    assert any("impact" in t for _, t in v.statustexts)


def test_applied_seq_counts_the_companions_packets(px4):
    sim, c = px4
    v = sim.vehicles[0]
    for _ in range(300):           # wraps the 8-bit sequence
        c.mav.ping_send(1, 1, 0, 0)
    wait_until(lambda: v.applied_seq >= c.mav.total_packets_sent, 5, "applied")
    assert v.applied_seq == c.mav.total_packets_sent


def test_paused_clock_keeps_link_and_offboard(tmp_path):
    """While simulated time is held (a lockstep master waiting), the link stays alive on the wall clock
    and an offboard vehicle does not fail safe: no simulated time has passed without setpoints."""
    from d3arc.config import Config
    from flight_sim.sim import Ports, Simulation
    sim = Simulation(Config(), 1, world=FlatWorld(0.0), ports=Ports(PORT + 300, PORT + 340, 0, 0))
    c = Client(PORT + 300)
    try:
        v = sim.vehicles[0]
        sim.step_until(1.5)
        v.params.set("MIS_TAKEOFF_ALT", 5.0)
        v.commander.arm(sim.t, False)
        v.commander.set_mode("TAKEOFF", sim.t)
        sim.step_until(10.0)
        c.wait("HEARTBEAT", 2)                # the client learns where the vehicle is
        c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 2552, 0.0, 0.0, -5.0,
                                                 0, 0, 0, 0, 0, 0, 0, 0)
        import time
        time.sleep(0.05)
        sim.step_until(sim.t + 0.05)
        assert v.commander.set_mode("OFFBOARD", sim.t) == mavlink.MAV_RESULT_ACCEPTED
        c.drain()
        time.sleep(2.5)                       # 2.5 wall seconds, no simulated time, no setpoints
        hb = [m for m in iter(lambda: c.m.recv_match(type="HEARTBEAT", blocking=False), None)]
        # The keepalive thread kept the link; it repeats the last streamed heartbeat (no news while time
        # is held: see test_a_keepalive_heartbeat_repeats_the_last_one_and_brings_no_news).
        assert len(hb) >= 1 and all(m.get_srcSystem() == 1 for m in hb)
        sim.keepalive()
        sim.step_until(sim.t + 0.2)
        assert v.commander.mode == "OFFBOARD"
        sim.step_until(sim.t + 2.0)           # now simulated time passes without setpoints: fail safe
        assert v.commander.mode == "HOLD"
    finally:
        c.close()
        sim.close()


def test_body_ned_velocity_and_takeoff_param7(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    # PX4 reads NAV_TAKEOFF param7 as AMSL; it applies to this take-off, MIS_TAKEOFF_ALT is unchanged
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                     v.geo.alt0_m + v.home[2] + 7.0) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] - v.home[2] > 6.3, 20, "takeoff")
    assert v.params["MIS_TAKEOFF_ALT"] == 2.5
    # yaw to east, then a BODY_NED velocity "forward" must move the vehicle east
    _offboard_here(c, v, yaw=math.pi / 2)
    wait_until(lambda: abs(math.degrees(v.body.state.yaw) % 360 - 90) < 3, 10, "yaw east")
    x0, y0, _ = v.position()
    with streaming(lambda: c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_BODY_NED,
                                                                    0b110111000111, 0, 0, 0, 2.0, 0, 0,
                                                                    0, 0, 0, 0, 0)):
        wait_until(lambda: v.position()[0] - x0 > 4.0, 10, "forward = east")
    assert abs(v.position()[1] - y0) < 1.0


def test_offboard_acceleration_setpoints_are_flown(px4):
    """An acceleration-only SET_POSITION_TARGET_LOCAL_NED (MAVSDK's set_acceleration_ned, type_mask 3135)
    is a setpoint PX4 flies: the vehicle accelerates at it and stays in OFFBOARD (it was ignored as
    "nothing to fly"; with MAVSDK the offboard failsafe then took the vehicle to HOLD and LAND)."""
    sim, c = px4
    v = _airborne(sim, c, alt=8.0)
    _offboard_here(c, v)
    wait_until(lambda: v.commander.mode == "OFFBOARD", 5, "offboard")
    t0 = v.t
    # 1 m/s^2 north for two simulated seconds, the height held by a zero vertical acceleration
    with streaming(lambda: c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3135,
                                                                    0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0)):
        wait_until(lambda: v.t > t0 + 2.0, 10, "two seconds")
        vy = v.body.state.vy
        assert v.commander.mode == "OFFBOARD"
    assert 1.4 < vy < 2.4, vy
    assert abs(v.body.state.vx) < 0.3


def test_position_mode_flies_manual_control_sticks(px4):
    """MANUAL_CONTROL (QGroundControl's virtual joystick, MAVSDK's manual_control) in PX4's position
    mode: pitch forward flies along the heading at stick x MPC_VEL_MANUAL, sticks centred brake and
    hold, yaw and throttle sticks turn and climb; COM_RC_IN_MODE 4 (stick input disabled) ignores them."""
    sim, c = px4
    v = _airborne(sim, c, alt=8.0)
    assert c.set_mode(PX4_POSCTL) == mavlink.MAV_RESULT_ACCEPTED
    vmax = v.params["MPC_VEL_MANUAL"]

    def sticks(x=0, y=0, z=500, r=0):
        return streaming(lambda: c.mav.manual_control_send(1, x, y, z, r, 0))

    def after(seconds):
        t0 = v.t
        wait_until(lambda: v.t > t0 + seconds, 10 + seconds, f"{seconds} s")

    with sticks(x=500):
        after(3.0)
        assert abs(v.body.state.vy - 0.5 * vmax) < 0.3 and abs(v.body.state.vx) < 0.2   # north = forward
    with sticks():
        after(3.0)
        x0, y0, z0 = v.position()
        after(1.0)
        assert math.dist(v.position(), (x0, y0, z0)) < 0.2
    with sticks(r=500, z=1000):
        after(1.0)
        assert v.body.state.r > math.radians(0.5 * v.params["MPC_MAN_Y_MAX"]) * 0.8 and v.body.state.vz > 1.0
    v.params.set("COM_RC_IN_MODE", 4)
    with sticks():
        after(2.0)
    x0, y0, _ = v.position()
    with sticks(x=1000):
        after(1.5)
    assert math.hypot(v.position()[0] - x0, v.position()[1] - y0) < 0.3


def test_rtl_returns_lands_and_disarms(px4):
    sim, c = px4
    v = _airborne(sim, c, 5.0)
    for name, value in ((b"RTL_RETURN_ALT", 10.0), (b"RTL_DESCEND_ALT", 5.0)):
        c.drain()
        c.mav.param_set_send(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        c.wait("PARAM_VALUE", 3, lambda m, n=name.decode(): m.param_id == n)
    hx, hy, _ = v.home
    lat, lon, _ = v.geo.to_geodetic(hx + 25.0, hy + 10.0, 0.0)
    assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                     lat, lon, v.geo.alt0_m + v.home[2] + 5.0) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: math.hypot(v.position()[0] - hx - 25.0, v.position()[1] - hy - 10.0) < 1.0, 20, "away")
    assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_ACCEPTED
    assert v.commander.mode == "RTL"
    peak = [0.0]

    def track():
        peak[0] = max(peak[0], v.position()[2] - v.home[2])
        return not v.commander.armed
    wait_until(track, 60, "RTL landed and disarmed")
    x, y, _ = v.position()
    assert math.hypot(x - hx, y - hy) < 1.0
    assert 9.0 < peak[0] < 11.5


def test_offboard_attitude_target(px4):
    sim, c = px4
    v = _airborne(sim, c, 6.0)
    hover = v.hover_thrust_n() / (v.qp.max_thrust_n * 4)
    from flight_sim.control.mathutil import quat_from_euler
    q = {"q": quat_from_euler(0.0, 0.0, 0.0), "thrust": hover}
    with streaming(lambda: c.mav.set_attitude_target_send(0, 1, 1, 0b00000111, list(q["q"]), 0, 0, 0, q["thrust"])):
        wait_until(lambda: v.commander.set_mode("OFFBOARD", v.t) == mavlink.MAV_RESULT_ACCEPTED
                   or v.commander.mode == "OFFBOARD", 3, "ofb")
        y0 = v.position()[1]
        q["q"], q["thrust"] = quat_from_euler(0.0, math.radians(-8.0), 0.0), hover * 1.02
        wait_until(lambda: v.position()[1] - y0 > 3.0, 10, "pitching forward flies north")
        assert abs(math.degrees(v.body.state.pitch) + 8.0) < 2.0
    # the stream stopped: fail-safe hold, level again
    wait_until(lambda: v.commander.mode == "HOLD", 5, "hold")


def test_message_intervals_are_per_link_as_px4s_mavlink_instances(tmp_path):
    """A companion that stops a stream on its link does not take it from the ground station's."""
    import time

    from d3arc.config import Config
    from flight_sim.sim import Ports, Simulation

    api_port, gcs_port = PORT + 300, PORT + 310
    sim = Simulation(Config(), 1, "px4", world=FlatWorld(0.0),
                     ports=Ports(api_port, api_port + 40, gcs_port, gcs_port + 20), tlog_dir=tmp_path)
    api, gcs = Client(api_port), Client(gcs_port)
    try:
        sim.step_until(0.5)
        for client in (api, gcs):                   # each has heard the vehicle, so it can answer it
            client.wait("HEARTBEAT", 3)
        interval, attitude = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE
        api.mav.command_long_send(1, 1, interval, 0, attitude, -1, 0, 0, 0, 0, 0)   # off, on the API link
        time.sleep(0.05)
        sim.step_until(0.6)
        assert api.wait("COMMAND_ACK", 3, lambda a: a.command == interval).result == mavlink.MAV_RESULT_ACCEPTED
        assert attitude not in sim.endpoints[0].link_streams[0] and attitude in sim.endpoints[0].link_streams[1]
        api.drain()
        gcs.drain()
        sim.step_until(2.0)
        api_types = {m.get_type() for m in iter(lambda: api.m.recv_match(blocking=False), None)}
        gcs_types = {m.get_type() for m in iter(lambda: gcs.m.recv_match(blocking=False), None)}
        assert "LOCAL_POSITION_NED" in api_types and "ATTITUDE" not in api_types
        assert {"LOCAL_POSITION_NED", "ATTITUDE"} <= gcs_types
    finally:
        api.close()
        gcs.close()
        sim.close()


def test_a_keepalive_heartbeat_repeats_the_last_one_and_brings_no_news(tmp_path):
    """While a lockstep master holds time, heartbeats go out on the wall clock to keep clients
    connected; one with news (armed, a new mode) would reach an agent waiting for that news at a
    moment of the wall clock, not of the mission's. So it repeats what the stream said last."""
    from d3arc.config import Config
    from flight_sim.sim import Ports, Simulation

    port = PORT + 20
    sim = Simulation(Config(), 1, "px4", world=FlatWorld(0.0), ports=Ports(port, port + 40, 0, 0))
    c = Client(port)
    try:
        sim.step_until(1.6)                              # streamed heartbeats: disarmed
        v, ep = sim.vehicles[0], sim.endpoints[0]
        c.drain()
        v.commander.arm(sim.t, False)                    # news, as a command taken in while time is held
        ep.keepalive(quiet_s=0.0)
        held = c.wait("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1)
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert not held.base_mode & armed                # not armed yet, as far as any client can tell
        sim.step_until(sim.t + 1.0)                      # the stream's next heartbeat brings it
        streamed = c.wait("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1 and m.base_mode & armed)
        assert streamed.base_mode & armed
    finally:
        c.close()
        sim.close()
