"""``--flavour ardupilot``: the same vehicle as ArduPilot Copter speaks it (autopilot 3, its mode
numbers, GUIDED take-off with param7, its setpoint masks, cast parameter encoding, streams only on
request, disarm on landing), flown the way pymavlink/MAVProxy users fly ArduPilot."""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..conftest import FlatWorld
from ..harness import Client, connected_sim, running_sim, streaming, wait_until

PORT = 26140


def _guided_takeoff(c, v, alt: float) -> None:
    """GUIDED, arm, NAV_TAKEOFF with the altitude in param7: how ArduPilot Copter is taken off."""
    c.drain()
    c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_GUIDED)
    # ArduPilot acks SET_MODE with the message's id for the command
    ack = c.wait("COMMAND_ACK", 3, lambda a: a.command == mavlink.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.position()[2] - v.home[2] > alt - 0.5, 20, "guided takeoff")


def test_ardupilot_guided_flight():
    with running_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as sim:
        c = Client(PORT)
        try:
            v = sim.vehicles[0]
            hb = c.wait("HEARTBEAT", 5)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mavlink.MAV_TYPE_QUADROTOR
            assert hb.custom_mode == mavlink.COPTER_MODE_LOITER
            # nothing but heartbeats until streams are asked for
            assert c.m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1.0) is None
            c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
            c.wait("GLOBAL_POSITION_INT", 5)
            # parameters: cast, not bytewise
            c.drain()
            c.mav.param_request_read_send(1, 1, b"DISARM_DELAY", -1)
            assert c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "DISARM_DELAY").param_value == 10.0
            wait_until(lambda: v.commander.gps_ok, 5, "gps")
            # takeoff outside GUIDED / disarmed: refused as ArduPilot does
            assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8.0) == mavlink.MAV_RESULT_FAILED
            _guided_takeoff(c, v, 8.0)
            assert v.commander.mode == "GUIDED"
            # position target, ArduPilot's position-only mask 3576, once (no stream rule in GUIDED)
            n0, e0, _ = v.world_to_local(*v.home)
            c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3576, n0 + 10, e0 - 5, -8.0,
                                                     0, 0, 0, 0, 0, 0, 0, 0)
            wait_until(lambda: math.dist(v.world_to_local(*v.position())[:2], (n0 + 10, e0 - 5)) < 0.5, 20, "goto")
            # velocity mask 3527 for a second: moves east
            x0 = v.position()[0]
            with streaming(lambda: c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3527,
                                                                            0, 0, 0, 0.0, 2.0, 0.0, 0, 0, 0, 0, 0)):
                wait_until(lambda: v.position()[0] - x0 > 3.0, 10, "velocity")
            # LAND: lands and disarms on touchdown
            c.drain()
            set_mode = mavlink.MAV_CMD_DO_SET_MODE
            c.mav.command_long_send(1, 1, set_mode, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    mavlink.COPTER_MODE_LAND, 0, 0, 0, 0, 0)
            assert c.wait("COMMAND_ACK", 3, lambda a: a.command == set_mode).result == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: not v.commander.armed, 40, "land and disarm")
            hb = c.wait("HEARTBEAT", 3, fresh=True)
            assert hb.custom_mode == mavlink.COPTER_MODE_LAND and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        finally:
            c.close()


def test_ardupilot_reports_only_the_nav_items_it_reaches():
    """ArduPilot says MISSION_ITEM_REACHED for the navigation commands it verifies, not for DO
    commands (unlike PX4, which reports every item)."""
    with running_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as sim:
        c = Client(PORT)
        try:
            v = sim.vehicles[0]
            c.wait("HEARTBEAT", 5)
            c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1)
            wait_until(lambda: v.commander.gps_ok, 5, "gps")
            _guided_takeoff(c, v, 6.0)
            hx, hy, _ = v.home
            lat1, lon1, _ = v.geo.to_geodetic(hx + 10, hy, 0)
            lat2, lon2, _ = v.geo.to_geodetic(hx + 10, hy + 10, 0)
            frame, wp = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT
            mission = mavlink.MAV_FRAME_MISSION
            items = [(0, frame, wp, 0.0, 2.0, 0.0, math.nan, int(lat1 * 1e7), int(lon1 * 1e7), 6.0),
                     (1, mission, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 4.0, -1.0, 0.0, 0, 0, math.nan),
                     (2, frame, wp, 0.0, 2.0, 0.0, math.nan, int(lat2 * 1e7), int(lon2 * 1e7), 6.0)]
            assert c.upload_mission(items) == mavlink.MAV_MISSION_ACCEPTED
            c.drain()
            c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_AUTO)
            reached = []
            while 2 not in reached:
                reached.append(c.wait("MISSION_ITEM_REACHED", 40).seq)
            assert reached == [0, 2]
            c.wait("MISSION_CURRENT", 5, lambda m: m.mission_state == mavlink.MISSION_STATE_COMPLETE)
            assert c.command(mavlink.MAV_CMD_DO_ORBIT, 10.0, 2.0) == mavlink.MAV_RESULT_UNSUPPORTED   # PX4's only
        finally:
            c.close()


def test_ardupilot_guided_waypoint_and_reposition_fly_there():
    """ArduPilot's guided waypoint (DroneKit's simple_goto): a lone MISSION_ITEM_INT with current = 2 in
    GUIDED flies there and is acknowledged, outside GUIDED it is an ERROR; DO_REPOSITION (MAVProxy's
    `guided`) switches to GUIDED itself only with its change-mode flag."""
    with running_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as sim:
        c = Client(PORT)
        try:
            v = sim.vehicles[0]
            c.wait("HEARTBEAT", 5)
            wait_until(lambda: v.commander.gps_ok, 5, "gps")
            hx, hy, hz = v.home
            lat, lon, _ = v.geo.to_geodetic(hx + 12, hy - 8, 0)

            def guided_item():
                c.drain()
                c.mav.mission_item_int_send(1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                            mavlink.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, int(lat * 1e7),
                                            int(lon * 1e7), 9.0, mavlink.MAV_MISSION_TYPE_MISSION)
                return c.wait("MISSION_ACK", 3).type

            assert guided_item() == mavlink.MAV_MISSION_ERROR            # in LOITER
            _guided_takeoff(c, v, 6.0)
            assert guided_item() == mavlink.MAV_MISSION_ACCEPTED
            wait_until(lambda: math.dist(v.position(), (hx + 12, hy - 8, hz + 9.0)) < 0.7, 30, "guided waypoint")
            assert v.mission.items(0) == []     # not a mission upload
            # DO_REPOSITION outside GUIDED: DENIED without the change-mode flag, flown in GUIDED with it
            c.drain()
            c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_LOITER)
            wait_until(lambda: v.commander.mode == "HOLD", 5, "LOITER")
            lat2, lon2, _ = v.geo.to_geodetic(hx, hy, 0)
            reposition, change_mode = mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            alt = v.geo.alt0_m + hz + 7.0
            assert c.command(reposition, -1, 0, 0, 0, lat2, lon2, alt) == mavlink.MAV_RESULT_DENIED
            assert c.command(reposition, -1, change_mode, 0, 0, lat2, lon2, alt) == mavlink.MAV_RESULT_ACCEPTED
            assert v.commander.mode == "GUIDED"
            wait_until(lambda: math.dist(v.position(), (hx, hy, hz + 7.0)) < 0.7, 30, "reposition")
        finally:
            c.close()


def test_ardupilot_second_flight_idles_until_takeoff():
    """Two flights in a row: armed again in GUIDED, ArduCopter idles on the ground until NAV_TAKEOFF and
    flies to that take-off's altitude, not to the first flight's last target (issue 20)."""
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as (sim, c):
        v = sim.vehicles[0]
        wait_until(lambda: v.commander.gps_ok, 5, "gps")
        _guided_takeoff(c, v, 6.0)
        n0, e0, _ = v.world_to_local(*v.home)
        c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3576, n0 + 8, e0, -12.0,
                                                 0, 0, 0, 0, 0, 0, 0, 0)
        wait_until(lambda: v.position()[2] - v.home[2] > 11.5, 20, "first flight's target")
        c.drain()
        c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_LAND)
        wait_until(lambda: not v.commander.armed, 60, "land and disarm")
        landed_at = v.position()
        # second flight: GUIDED, arm, and nothing moves until the take-off
        c.drain()
        c.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.COPTER_MODE_GUIDED)
        wait_until(lambda: v.commander.mode == "GUIDED", 5, "GUIDED")
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        t0 = sim.t
        wait_until(lambda: sim.t > t0 + 3.0, 10, "3 s armed on the ground")
        assert v.commander.armed and v.commander.landed
        assert v.position()[2] - landed_at[2] < 0.05
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0) == mavlink.MAV_RESULT_ACCEPTED
        wait_until(lambda: v.position()[2] - v.home[2] > 3.5, 20, "second take-off")
        t1 = sim.t
        wait_until(lambda: sim.t > t1 + 3.0, 10, "hovering")
        x, y, z = v.position()
        assert abs(z - v.home[2] - 4.0) < 0.5 and math.dist((x, y), landed_at[:2]) < 0.7


def _heading_deg(v) -> float:
    return math.degrees(v.body.state.yaw) % 360.0


def _off_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_a_target_without_yaw_undoes_condition_yaw_as_arducopter_does():
    """ArduCopter 4.x: a position-only target (mask 3576) puts the yaw back to its default, facing the
    way to the target, so a CONDITION_YAW before it is undone; the heading carried in the target
    (mask 2552) is flown. The agent's link once sent 3576 every 500 ms after a CONDITION_YAW (issue 21)."""
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as (sim, c):
        v = sim.vehicles[0]
        wait_until(lambda: v.commander.gps_ok, 5, "gps")
        _guided_takeoff(c, v, 6.0)
        n0, e0, _ = v.world_to_local(*v.position())
        start = _heading_deg(v)
        assert _off_deg(start, 90.0) > 60.0    # the vehicle starts facing north

        def position_only():
            c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3576, n0, e0, -6.0,
                                                     0, 0, 0, 0, 0, 0, 0, 0)

        assert c.command(mavlink.MAV_CMD_CONDITION_YAW, 90.0, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        # Alone, CONDITION_YAW turns the hovering vehicle to 90 deg.
        wait_until(lambda: _off_deg(_heading_deg(v), 90.0) < 3.0, 10, "CONDITION_YAW alone")
        assert c.command(mavlink.MAV_CMD_CONDITION_YAW, start, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        wait_until(lambda: _off_deg(_heading_deg(v), start) < 3.0, 10, "back to the start heading")
        # With position-only targets every 0.5 s, the same CONDITION_YAW never gets there.
        t0 = sim.t
        with streaming(position_only, period_s=0.1):
            assert c.command(mavlink.MAV_CMD_CONDITION_YAW, 90.0, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
            closest = 180.0
            while sim.t < t0 + 5.0:
                closest = min(closest, _off_deg(_heading_deg(v), 90.0))
                time.sleep(0.02)
        assert closest > 45.0, closest
        assert _off_deg(_heading_deg(v), start) < 5.0
        # A target that carries the heading reaches it in about 2 s of simulated time.
        t1 = sim.t

        def with_yaw():
            c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 2552, n0, e0, -6.0,
                                                     0, 0, 0, 0, 0, 0, math.radians(90.0), 0)

        with streaming(with_yaw, period_s=0.1):
            wait_until(lambda: _off_deg(_heading_deg(v), 90.0) < 3.0, 10, "heading in the target")
        assert sim.t - t1 < 4.0
        # A position-only target far off: the nose turns to the way there (WP_YAW_BEHAVIOR 2).
        c.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3576, n0 - 30, e0, -6.0,
                                                 0, 0, 0, 0, 0, 0, 0, 0)
        wait_until(lambda: _off_deg(_heading_deg(v), 180.0) < 5.0, 10, "facing the way south")


def test_ardupilot_refuses_intervals_for_what_it_never_sends_and_keeps_the_rates_asked():
    """SET_MESSAGE_INTERVAL: FAILED (as ArduPilot's set_message_interval answers an unknown message) for
    OBSTACLE_DISTANCE, which ArduPilot receives and never sends; the rates asked for the others are the
    rates that arrive, and nothing else streams."""
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as (sim, c):
        interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert c.command(interval, mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE, 1e5) == mavlink.MAV_RESULT_FAILED
        assert c.command(interval, mavlink.MAVLINK_MSG_ID_ODOMETRY, 1e5) == mavlink.MAV_RESULT_FAILED
        for mid in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            assert c.command(interval, mid, 5e4) == mavlink.MAV_RESULT_ACCEPTED
        assert c.command(interval, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e6) == mavlink.MAV_RESULT_ACCEPTED
        # REQUEST_DATA_STREAM's EXTRA3 group does not turn OBSTACLE_DISTANCE on either.
        c.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA3, 2, 1)
        c.drain()
        stamps: dict[str, list[int]] = {}
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            m = c.m.recv_match(blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == 1:
                stamps.setdefault(m.get_type(), []).append(getattr(m, "time_boot_ms", 0))
        for name in ("ATTITUDE", "LOCAL_POSITION_NED"):
            ts = stamps[name]
            rate = (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)
            assert 18.0 < rate < 22.0, (name, rate)
        assert "SYS_STATUS" in stamps and "EXTENDED_SYS_STATE" in stamps   # asked for, and the group's
        assert "OBSTACLE_DISTANCE" not in stamps and "ODOMETRY" not in stamps
        assert "GLOBAL_POSITION_INT" not in stamps and "VFR_HUD" not in stamps   # never asked for


def test_ardupilot_without_a_mount_fails_gimbal_commands():
    """MNT1_TYPE 0 (Copter SITL's default): no mount, so every mount command FAILS and no gimbal
    message goes out; a mount configured again answers."""
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0, flavour="ardupilot") as (sim, c):
        v = sim.vehicles[0]
        c.drain()
        c.mav.param_set_send(1, 1, b"MNT1_TYPE", 0, mavlink.MAV_PARAM_TYPE_INT32)
        assert c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "MNT1_TYPE").param_value == 0
        assert not v.has_mount
        failed = mavlink.MAV_RESULT_FAILED
        assert c.command(mavlink.MAV_CMD_DO_MOUNT_CONTROL, -30, 0, 0, 0, 0, 0,
                         mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING) == failed
        assert c.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1) == failed
        assert c.command(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -30, 0, math.nan, math.nan) == failed
        interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert c.command(interval, mavlink.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, 1e5) == \
            mavlink.MAV_RESULT_ACCEPTED
        assert c.m.recv_match(type="GIMBAL_DEVICE_ATTITUDE_STATUS", blocking=True, timeout=1.0) is None
        c.mav.param_set_send(1, 1, b"MNT1_TYPE", 1, mavlink.MAV_PARAM_TYPE_INT32)
        c.wait("PARAM_VALUE", 3, lambda m: m.param_id == "MNT1_TYPE")
        assert c.command(mavlink.MAV_CMD_DO_MOUNT_CONTROL, -30, 0, 0, 0, 0, 0,
                         mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING) == mavlink.MAV_RESULT_ACCEPTED
        c.wait("GIMBAL_DEVICE_ATTITUDE_STATUS", 3)
