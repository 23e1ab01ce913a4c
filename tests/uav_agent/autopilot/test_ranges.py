"""DISTANCE_SENSOR / OBSTACLE_DISTANCE fields -> body-frame range readings."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from uav_agent.autopilot.ranges import UINT16_MAX, from_distance_sensor, from_obstacle_distance


def ds(**kw):
    base = {"time_boot_ms": 1200, "min_distance": 10, "max_distance": 4000, "current_distance": 150,
            "type": mavlink.MAV_DISTANCE_SENSOR_LASER, "id": 3, "orientation": mavlink.MAV_SENSOR_ROTATION_NONE,
            "covariance": 0, "horizontal_fov": 0.0,
            "vertical_fov": 0.0, "quaternion": [0.0, 0.0, 0.0, 0.0], "signal_quality": 0}
    base.update(kw)
    return base


def test_distance_sensor_units_and_yaw_steps():
    r = from_distance_sensor(ds(orientation=mavlink.MAV_SENSOR_ROTATION_YAW_90), default_half_fov_deg=30.0)
    assert (r.sensor_id, r.bearing_deg, r.elevation_deg, r.distance_m) == (3, 90.0, 0.0, 1.5)
    assert r.half_fov_deg == 30.0 and r.time_boot_ms == 1200 and r.max_range_m == 40.0


def test_distance_sensor_out_of_range_and_too_close():
    assert from_distance_sensor(ds(current_distance=4000), default_half_fov_deg=30.0).distance_m == math.inf
    assert from_distance_sensor(ds(current_distance=4001), default_half_fov_deg=30.0).distance_m == math.inf
    assert from_distance_sensor(ds(current_distance=3), default_half_fov_deg=30.0).distance_m == pytest.approx(0.1)


def test_distance_sensor_up_down_and_fov():
    down = from_distance_sensor(ds(orientation=mavlink.MAV_SENSOR_ROTATION_PITCH_270, horizontal_fov=math.radians(20)),
                                default_half_fov_deg=30.0)
    assert down.elevation_deg == -90.0 and down.half_fov_deg == pytest.approx(10.0)
    up = from_distance_sensor(ds(orientation=mavlink.MAV_SENSOR_ROTATION_PITCH_90), default_half_fov_deg=30.0)
    assert up.elevation_deg == 90.0


def test_distance_sensor_custom_orientation_from_quaternion():
    yaw = math.radians(120.0)
    q = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    custom = mavlink.MAV_SENSOR_ROTATION_CUSTOM
    r = from_distance_sensor(ds(orientation=custom, quaternion=q), default_half_fov_deg=30.0)
    assert r.bearing_deg == pytest.approx(120.0) and r.elevation_deg == pytest.approx(0.0, abs=1e-9)
    # Pitched down 90 degrees: looks at the ground.
    p = math.radians(-90.0)
    r = from_distance_sensor(ds(orientation=custom, quaternion=[math.cos(p / 2), 0, math.sin(p / 2), 0]),
                             default_half_fov_deg=30.0)
    assert r.elevation_deg == pytest.approx(-90.0)
    # An unset quaternion with the custom orientation: direction unknown, reading dropped.
    assert from_distance_sensor(ds(orientation=custom), default_half_fov_deg=30.0) is None


def od(**kw):
    base = {"time_usec": 2_500_000, "sensor_type": mavlink.MAV_DISTANCE_SENSOR_LASER, "distances": [UINT16_MAX] * 72,
            "increment": 0, "min_distance": 20, "max_distance": 4000, "increment_f": 60.0, "angle_offset": 0.0,
            "frame": mavlink.MAV_FRAME_BODY_FRD}
    base.update(kw)
    return base


def test_obstacle_distance_body_frame():
    distances = [150, 4001, 3000, 10, 4000, 500] + [UINT16_MAX] * 66
    rs = from_obstacle_distance(od(distances=distances))
    assert [r.bearing_deg for r in rs] == [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
    assert [r.distance_m for r in rs] == [1.5, math.inf, 30.0, 0.2, math.inf, 5.0]
    assert all(r.half_fov_deg == 30.0 and r.time_boot_ms == 2500 for r in rs)


def test_obstacle_distance_north_aligned_uses_yaw_and_integer_increment():
    rs = from_obstacle_distance(od(distances=[100, 200] + [UINT16_MAX] * 70, increment=45, increment_f=0.0,
                                   frame=mavlink.MAV_FRAME_LOCAL_NED, angle_offset=10.0), yaw_deg=90.0)
    assert [r.bearing_deg for r in rs] == [280.0, 325.0]


def test_packet_headers_for_the_lockstep_counts():
    from uav_agent.autopilot.transport import packet_headers

    command_long, heartbeat = mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_HEARTBEAT
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    buf = b""
    for seq in (254, 255, 0):
        mav.seq = seq
        buf += mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    mav.seq = 1
    hb = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                              mavlink.MAV_STATE_ACTIVE).pack(mav)
    assert packet_headers(buf) == [(254, 245, command_long), (255, 245, command_long), (0, 245, command_long)]
    assert packet_headers(hb) == [(1, 245, heartbeat)]
    from pymavlink.dialects.v10 import common as mavlink1
    v1 = mavlink1.MAVLink(None, srcSystem=3, srcComponent=1)
    v1.seq = 7
    v1_hb = v1.heartbeat_encode(mavlink1.MAV_TYPE_QUADROTOR, mavlink1.MAV_AUTOPILOT_PX4, 0, 0,
                                mavlink1.MAV_STATE_ACTIVE).pack(v1)
    assert packet_headers(hb + v1_hb) == [(1, 245, heartbeat), (7, 3, heartbeat)]


def test_the_link_reads_obstacle_messages_when_asked_as_if_on_arrival():
    """The link turns OBSTACLE_DISTANCE messages into readings only when its ranges are asked for;
    what it then holds is what applying each message on arrival gives (a slot the newest leaves
    unused keeps the last value another message gave it)."""
    from uav_agent.autopilot.px4 import Px4Link

    link = Px4Link("udpin://127.0.0.1:14540")
    expected = {}
    for k in range(20):
        distances = [100 + k + i for i in range(72)]
        if k % 3:
            distances[k] = UINT16_MAX            # a slot this message leaves unused
        msg = od(distances=distances, time_usec=1_000_000 * (k + 1), increment_f=5.0)
        link._yaw_deg = 10.0 * k
        link._on_obstacle_distance(1, msg)
        expected.update({r.sensor_id: r for r in from_obstacle_distance(msg, yaw_deg=10.0 * k)})
        if k in (2, 19):
            got = {r.sensor_id: r for r in link.obstacle_ranges().readings}
            assert got == expected


def test_unread_obstacle_messages_are_bounded_and_a_covered_one_is_dropped_unread():
    from uav_agent.autopilot.telemetry import OBSTACLE_PENDING_MAX
    from uav_agent.autopilot.px4 import Px4Link

    link = Px4Link("udpin://127.0.0.1:14540")
    full = [300] * 72
    link._on_obstacle_distance(1, od(distances=full, increment_f=5.0, time_usec=1_000_000))
    link._on_obstacle_distance(1, od(distances=full, increment_f=5.0, time_usec=2_000_000))
    assert len(link._obstacle_pending) == 1          # the first is overwritten in every slot
    expected = {r.sensor_id: r for r in from_obstacle_distance(od(distances=full, increment_f=5.0,
                                                                  time_usec=2_000_000))}
    for k in range(OBSTACLE_PENDING_MAX + 4):         # each uses a slot of its own: none covers another
        distances = [UINT16_MAX] * 72
        distances[k] = 100 + k
        msg = od(distances=distances, increment_f=5.0, time_usec=3_000_000 + k)
        link._on_obstacle_distance(1, msg)
        expected.update({r.sensor_id: r for r in from_obstacle_distance(msg)})
        assert len(link._obstacle_pending) <= OBSTACLE_PENDING_MAX
    assert {r.sensor_id: r for r in link.obstacle_ranges().readings} == expected
