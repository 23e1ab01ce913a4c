"""uav-camera's window rules on a fake clock: the buffer serves past instants, refuses what it cannot
serve with why, stamps real capture times on the asker's clock and the telemetry's pose, no ground truth."""

from __future__ import annotations

import math

import pytest

from comms.messages import decode
from d3arc.geo import GeoFrame
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from uav_agent.camera.capture import FrameBuffer
from uav_agent.camera.service import CameraService, WindowRefused
from uav_agent.camera.telemetry import NoPose, PoseListener, gimbal_angles, parse_udp
from comms.messages import WindowQuery

FPS = 10.0


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _listener(clock) -> PoseListener:
    poses = PoseListener("127.0.0.1", 0, sysid=1, geo=GeoFrame(), clock=clock)
    poses.sock.close()     # fed by hand: no thread, no socket needed
    return poses


def _msg(factory, src_comp=1, src_sys=1):
    msg = factory()
    msg._header = mavlink.MAVLink_header(msg.id, srcSystem=src_sys, srcComponent=src_comp)
    return msg


def _feed(poses: PoseListener, t: float, xyz=(12.0, -7.0, 40.0), yaw_deg=45.0, tilt_deg=30.0, pan_deg=10.0):
    lat, lon, alt = poses.geo.to_geodetic(*xyz)
    poses.take(_msg(lambda: mavlink.MAVLink_global_position_int_message(
        0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0, 0, 0, 0, 0)), t)
    poses.take(_msg(lambda: mavlink.MAVLink_attitude_message(
        0, math.radians(2.0), math.radians(-3.0), math.radians(yaw_deg), 0, 0, 0)), t)
    # flight-sim's gimbal quaternion (flight_sim/autopilot/gimbal.py): pitch then yaw relative to the nose.
    p, y = math.radians(-tilt_deg) * 0.5, math.radians(pan_deg) * 0.5
    q = [math.cos(p) * math.cos(y), -math.sin(p) * math.sin(y), math.sin(p) * math.cos(y), math.cos(p) * math.sin(y)]
    poses.take(_msg(lambda: mavlink.MAVLink_gimbal_device_attitude_status_message(
        0, 0, 0, mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, q, 0, 0, 0, 0), src_comp=154), t)


@pytest.fixture
def camera():
    clock = FakeClock()
    buffer = FrameBuffer(keep_s=3.0, period_s=1 / FPS)
    for k in range(31):                       # captures at 97.0 .. 100.0 s, 0.1 s apart
        buffer.add(97.0 + k / FPS, f"jpeg{k}".encode())
    poses = _listener(clock)
    for k in range(31):
        _feed(poses, 97.0 + k / FPS)
    return CameraService(3, buffer, poses, FPS, max_ahead_s=5.0, clock=clock), buffer, poses, clock


def test_a_past_window_is_served_from_the_buffer_on_the_askers_clock(camera):
    service, _, _, _ = camera
    # The asker's clock reads 20.0 when the camera's reads 100.0: its t0 = 18.5 is 98.5 here.
    batch = service.window(WindowQuery(t0=18.5, n=5, fps=5.0, now=20.0), arrived=100.0)
    assert batch.robot == 3 and batch.sent_at_s == 18.5
    assert [f.jpeg for f in batch.frames] == [b"jpeg15", b"jpeg17", b"jpeg19", b"jpeg21", b"jpeg23"]
    assert [f.sim_time_s for f in batch.frames] == pytest.approx([18.5, 18.7, 18.9, 19.1, 19.3])
    f = batch.frames[0]
    assert f.position_m == pytest.approx((12.0, -7.0, 40.0), abs=0.02)
    assert f.attitude_deg == pytest.approx((2.0, -3.0, 45.0)) and f.gimbal_deg == pytest.approx((30.0, 10.0))
    assert f.fire_share is None
    assert decode(batch.encode()) == batch     # None travels


@pytest.mark.parametrize("query, words", [
    (WindowQuery(t0=10.0, n=5, fps=10.0, now=20.0), "before the oldest capture kept"),
    (WindowQuery(t0=30.0, n=5, fps=10.0, now=20.0), "ends 10.4 s from now; at most 5 s ahead"),
    (WindowQuery(t0=19.0, n=5, fps=25.0, now=20.0), "above the camera's capture rate 10"),
    (WindowQuery(t0=15.0, n=50, fps=10.0, now=20.0), "more than the 3 s of captures kept"),
])
def test_windows_the_buffer_cannot_serve_are_refused_with_why(camera, query, words):
    service = camera[0]
    with pytest.raises(WindowRefused, match=words):
        service.window(query, arrived=100.0)


def test_a_window_past_the_end_of_the_source_is_refused_without_waiting(camera):
    service, buffer, _, clock = camera
    buffer.end("video 'clip.avi' ended after 31 frames")
    with pytest.raises(WindowRefused, match=r"ended after 31 frames: no frame for t = 20\.100"):
        service.window(WindowQuery(t0=20.0, n=10, fps=10.0, now=20.0), arrived=100.0)
    assert clock.t == 100.0        # the fake clock never moved: nothing waited for it


def test_frames_without_telemetry_near_them_are_refused(camera):
    service, buffer, _, _ = camera
    service.poses = _listener(FakeClock())
    with pytest.raises(WindowRefused, match="no telemetry within 1 s of the capture for position, attitude, gimbal"):
        service.window(WindowQuery(t0=19.0, n=2, fps=10.0, now=20.0), arrived=100.0)


def test_without_now_t0_is_unix_time(camera):
    service, _, _, _ = camera
    unix_now = 100.0 + service._unix_minus_clock
    batch = service.window(WindowQuery(t0=unix_now - 1.0, n=3, fps=10.0), arrived=100.0)
    assert [f.jpeg for f in batch.frames] == [b"jpeg20", b"jpeg21", b"jpeg22"]
    assert batch.frames[0].sim_time_s == pytest.approx(unix_now - 1.0)


def test_telemetry_of_another_system_or_a_stale_pose_is_not_stamped():
    clock = FakeClock()
    poses = _listener(clock)
    poses.take(_msg(lambda: mavlink.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0), src_sys=7), 100.0)
    assert poses.received == 0
    _feed(poses, 90.0)
    with pytest.raises(NoPose, match=r"position \(10\.0 s off\)"):
        poses.pose_at(100.0, max_age_s=1.0)


def test_gimbal_yaw_in_the_earth_frame_is_made_relative_to_the_nose():
    p, y = math.radians(-20.0) * 0.5, math.radians(100.0) * 0.5
    q = [math.cos(p) * math.cos(y), -math.sin(p) * math.sin(y), math.sin(p) * math.cos(y), math.cos(p) * math.sin(y)]
    assert gimbal_angles(q, mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME, 90.0) == pytest.approx((20.0, 10.0))
    assert gimbal_angles(q, mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK, None) is None
    assert gimbal_angles(q, 0, None) == pytest.approx((20.0, 100.0))


def test_window_parameters_round_trip_and_bad_ones_name_the_fault():
    q = WindowQuery(t0=1.25, n=33, fps=11.0, now=1.5)
    assert WindowQuery.parse(q.parameters()) == q
    assert WindowQuery(1.25, 33, 11.0).parameters() == "t0=1.250000;n=33;fps=11"   # flight-sim's form
    for bad, words in (("t0=1;n=3", "missing parameter 'fps'"), ("t0=x;n=3;fps=1", "bad window parameters"),
                       ("t0=1;n=0;fps=1", "out of range"), ("t0=nan;n=1;fps=1", "not finite")):
        with pytest.raises(ValueError, match=words):
            WindowQuery.parse(bad)
    assert parse_udp("udpin:0.0.0.0:14600") == ("0.0.0.0", 14600)
    with pytest.raises(ValueError, match="udpin:HOST:PORT"):
        parse_udp("serial:/dev/ttyS1")
