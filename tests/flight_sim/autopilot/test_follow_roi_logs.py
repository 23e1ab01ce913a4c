"""Follow-me (AUTO_FOLLOW_TARGET with FOLLOW_TARGET messages), the gimbal's region of interest (the
ROI commands and mission items) and the log protocol (LOG_REQUEST_LIST/DATA/END, LOG_ERASE), spoken
with pymavlink to an in-process simulation."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..conftest import FlatWorld
from ..harness import PX4_AUTO, PX4_AUTO_LOITER, connected_sim, streaming, wait_until
from .test_mavlink_protocol import _airborne

PORT = 28540
PX4_AUTO_FOLLOW_TARGET = 8
INT32_MIN = -2 ** 31


@pytest.fixture
def px4(tmp_path):
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, tlog_dir=tmp_path) as sim_and_client:
        yield sim_and_client


def _set_param(c, name: str, value: float, ptype=mavlink.MAV_PARAM_TYPE_REAL32):
    c.drain()
    c.mav.param_set_send(1, 1, name.encode(), value, ptype)
    return c.wait("PARAM_VALUE", 5, lambda m: m.param_id == name).param_value


def _latlon(v, x, y):
    lat, lon, _ = v.geo.to_geodetic(x, y, 0.0)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


# -- follow-me -------------------------------------------------------------------------------------

def test_follow_target_keeps_distance_angle_and_height_from_a_moving_target_then_hold(px4):
    sim, c = px4
    v = _airborne(sim, c, alt=10.0)
    assert _set_param(c, "FLW_TGT_DST", 12.0) == pytest.approx(12.0)
    assert _set_param(c, "FLW_TGT_HT", 15.0) == pytest.approx(15.0)
    _set_param(c, "FLW_TGT_FA", 90.0)        # on the target's right
    x0, y0, _ = v.position()
    t0 = v.t
    speed = 2.0                              # m/s north, in simulated time

    def send_target():
        y = y0 + 10.0 + speed * (v.t - t0)
        lat, lon = _latlon(v, x0, y)
        c.mav.follow_target_send(0, 1, lat, lon, v.geo.alt0_m + v.home[2], [0.0] * 3, [0.0] * 3,
                                 [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0)
        return y

    with streaming(send_target, 0.1):
        assert c.set_mode(PX4_AUTO, PX4_AUTO_FOLLOW_TARGET) == mavlink.MAV_RESULT_ACCEPTED
        hb = c.wait("HEARTBEAT", 3, lambda m: m.custom_mode >> 24 == PX4_AUTO_FOLLOW_TARGET, fresh=True)
        assert (hb.custom_mode >> 16) & 0xFF == PX4_AUTO

        def on_station():
            x, y, z = v.position()
            ty = y0 + 10.0 + speed * (v.t - t0)
            # 90 degrees from a northbound course: 12 m east of the target, abreast of it, 15 m up.
            return (abs(x - (x0 + 12.0)) < 1.5 and abs(y - ty) < 2.5 and abs(z - v.home[2] - 15.0) < 1.0
                    and abs(v.body.state.vy - speed) < 0.5)

        wait_until(on_station, 40, "on station beside the moving target")
        heading = math.degrees(v.body.state.yaw) % 360.0
        assert abs((heading - 270.0 + 180.0) % 360.0 - 180.0) < 10.0       # facing the target (west)
        assert v.gimbal.pitch < -20.0                                       # the camera on it, 15 m below
        assert c.set_mode(PX4_AUTO, PX4_AUTO_LOITER) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: math.hypot(v.body.state.vx, v.body.state.vy) < 0.2, 20, "stopped in HOLD")
    p = v.position()
    sim_t = v.t
    wait_until(lambda: v.t > sim_t + 3.0, 10, "3 s of hold")
    assert math.dist(p, v.position()) < 0.5 and v.commander.mode == "HOLD"


def test_follow_target_refused_on_the_ground_and_bad_targets_ignored(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    assert c.set_mode(PX4_AUTO, PX4_AUTO_FOLLOW_TARGET) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    _airborne(sim, c, alt=10.0)
    assert c.set_mode(PX4_AUTO, PX4_AUTO_FOLLOW_TARGET) == mavlink.MAV_RESULT_ACCEPTED
    p = v.position()
    # MAVSDK's NaN latitude reaches the wire as INT32_MIN: refused with a warning, the vehicle holds.
    c.drain()
    for _ in range(5):
        c.mav.follow_target_send(0, 1, INT32_MIN, INT32_MIN, math.nan, [math.nan] * 3, [math.nan] * 3,
                                 [1.0, math.nan, math.nan, math.nan], [math.nan] * 3, [math.nan] * 3, 0)
    st = c.wait("STATUSTEXT", 3, lambda m: "invalid target" in m.text)
    assert st.severity == mavlink.MAV_SEVERITY_WARNING
    wait_until(lambda: v.follow.rejected == 5, 3, "all five refused")
    sim_t = v.t
    wait_until(lambda: v.t > sim_t + 2.0, 10, "2 s")
    assert math.dist(p, v.position()) < 1.0 and v.commander.mode == "FOLLOW_TARGET"
    # A target heard once and then silent is lost after TARGET_TIMEOUT_S: the vehicle holds again.
    lat, lon = _latlon(v, p[0] + 20.0, p[1])
    c.mav.follow_target_send(0, 1, lat, lon, math.nan, [0.0] * 3, [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3,
                             [0.0] * 3, 0)
    c.wait("STATUSTEXT", 10, lambda m: "target lost" in m.text)


# -- region of interest ----------------------------------------------------------------------------

def test_roi_location_points_the_gimbal_while_flying_and_roi_none_releases_it(px4):
    sim, c = px4
    v = _airborne(sim, c, alt=20.0)
    x, y, _ = v.position()
    roi = (x + 40.0, y, v.home[2])                 # 40 m east, on the ground: 20 m down
    lat, lon = _latlon(v, roi[0], roi[1])
    # NaN latitude: DENIED (COMMAND_LONG, AMSL altitude as PX4 reads param7)
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, math.nan, lon / 1e7,
                     v.geo.alt0_m) == mavlink.MAV_RESULT_DENIED
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, lat / 1e7, lon / 1e7,
                     v.geo.alt0_m + roi[2]) == mavlink.MAV_RESULT_ACCEPTED

    def aimed():
        (px, py, pz), _, pitch, gyaw = v.camera_pose()
        want_pitch = math.degrees(math.atan2(roi[2] - pz, math.hypot(roi[0] - px, roi[1] - py)))
        want_yaw = math.degrees(math.atan2(roi[0] - px, roi[1] - py)) % 360.0
        return abs(pitch - want_pitch) < 2.0 and abs((gyaw - want_yaw + 180.0) % 360.0 - 180.0) < 3.0

    wait_until(aimed, 10, "gimbal on the ROI")
    # Fly north past it, turning: the gimbal keeps on the place.
    assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.radians(200.0),
                     *_deg(_latlon(v, x + 20.0, y + 30.0)), math.nan) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.position()[1] > y + 15.0, 20, "flying north")
    assert aimed()
    wait_until(lambda: math.hypot(v.body.state.vx, v.body.state.vy) < 0.3 and aimed(), 20, "there, still aimed")
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI_NONE) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: abs(v.gimbal.pitch) < 0.5 and abs(v.gimbal.yaw_rel) < 0.5, 5, "gimbal neutral")
    assert v.gimbal.roi is None
    # DO_SET_ROI's modes: LOCATION as 195 in a COMMAND_INT (altitude above home), WPINDEX unsupported.
    c.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_SET_ROI, 0, 0,
                           mavlink.MAV_ROI_LOCATION, 0, 0, 0, lat, lon, 0.0)
    assert c.wait("COMMAND_ACK", 3, lambda a: a.command == mavlink.MAV_CMD_DO_SET_ROI).result == \
        mavlink.MAV_RESULT_ACCEPTED
    assert v.gimbal.roi is not None and v.gimbal.roi[2] == pytest.approx(v.home[2], abs=0.01)
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_ROI_WPINDEX, 1) == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_ROI_NONE) == mavlink.MAV_RESULT_ACCEPTED
    assert v.gimbal.roi is None


def _deg(latlon):
    return latlon[0] / 1e7, latlon[1] / 1e7


def test_roi_mission_items_aim_then_release(px4):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    x, y, _ = v.position()
    roi_lat, roi_lon = _latlon(v, x - 30.0, y + 30.0)
    wp1, wp2 = _latlon(v, x, y + 30.0), _latlon(v, x, y + 5.0)
    G, R = mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [(0, R, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 10.0),
             (1, R, mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, roi_lat, roi_lon, 0.0),
             (2, R, mavlink.MAV_CMD_NAV_WAYPOINT, 3.0, 0, 0, math.nan, wp1[0], wp1[1], 10.0),
             (3, G, mavlink.MAV_CMD_DO_SET_ROI_NONE, 0, 0, 0, 0, 0, 0, 0.0),
             (4, R, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, math.nan, wp2[0], wp2[1], 10.0)]
    assert c.upload_mission(items) == mavlink.MAV_MISSION_ACCEPTED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.wait("MISSION_ITEM_REACHED", 30, lambda m: m.seq == 1)
    assert v.gimbal.roi is not None
    wait_until(lambda: v.navigator.mission_index >= 2 and v.gimbal.pitch < -10.0
               and abs((v.camera_pose()[3] - 315.0 + 180.0) % 360.0 - 180.0) < 20.0, 20,
               "gimbal towards the north-west ROI, down")
    c.wait("MISSION_ITEM_REACHED", 40, lambda m: m.seq == 3)
    wait_until(lambda: abs(v.gimbal.pitch) < 0.5 and v.gimbal.roi is None, 5, "released to neutral")


# -- the log protocol ------------------------------------------------------------------------------

def _list(c):
    c.drain()
    c.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    return c.wait("LOG_ENTRY", 5)


def _download(c, log_id, size, ofs=0, count=0xFFFFFFFF, timeout=30.0):
    c.mav.log_request_data_send(1, 1, log_id, ofs, count)
    got = {}
    while sum(len(b) for b in got.values()) < min(size - ofs, count):
        m = c.wait("LOG_DATA", timeout, lambda d: d.id == log_id)
        got[m.ofs] = bytes(m.data[:m.count])
        if m.count < 90:
            break
    return b"".join(got[k] for k in sorted(got))


def test_log_list_and_download_is_the_tlog_as_listed(px4, tmp_path):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.t > 2.0, 10, "2 s of telemetry")
    e = _list(c)
    assert (e.id, e.num_logs, e.last_log_num) == (0, 1, 0)
    assert e.size > 1000 and e.time_utc == int(sim.epoch_unix)
    data = _download(c, 0, e.size)
    disk = (tmp_path / "vehicle1.tlog").read_bytes()
    assert len(data) == e.size and disk[:e.size] == data
    # pymavlink reads the download as a whole tlog: every packet, the last one complete
    path = tmp_path / "download.tlog"
    path.write_bytes(data)
    mlog = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    kinds, n = set(), 0
    while (m := mlog.recv_match()) is not None:
        kinds.add(m.get_type())
        n += 1
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"} <= kinds and "BAD_DATA" not in kinds and n > 50
    # a range in the middle, and past the end: one empty LOG_DATA (the end of the log), as PX4
    assert _download(c, 0, e.size, ofs=900, count=200) == disk[900:1100]
    c.mav.log_request_data_send(1, 1, 0, e.size + 10, 90)
    end = c.wait("LOG_DATA", 5)
    assert (end.count, end.ofs) == (0, e.size + 10)
    c.mav.log_request_end_send(1, 1)


def test_log_unknown_id_warns_and_erase_empties_the_log(px4, tmp_path):
    sim, c = px4
    v = sim.vehicles[0]
    wait_until(lambda: v.t > 1.0, 10, "1 s of telemetry")
    e = _list(c)
    c.drain()
    c.mav.log_request_data_send(1, 1, 7, 0, 90)
    st = c.wait("STATUSTEXT", 3, lambda m: "no log 7" in m.text)
    assert st.severity == mavlink.MAV_SEVERITY_WARNING
    assert c.m.recv_match(type="LOG_DATA", blocking=True, timeout=0.5) is None      # PX4 sends none
    c.mav.log_erase_send(1, 1)
    c.wait("STATUSTEXT", 3, lambda m: "Logs erased" in m.text)
    assert _list(c).size < e.size


def test_no_tlog_lists_no_logs(tmp_path):
    with connected_sim(FlatWorld(0.0), PORT + 50, n=1, speed=5.0, tlog_dir=None) as (sim, c):
        e = _list(c)
        assert e.num_logs == 0
