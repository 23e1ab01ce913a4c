"""`uav-camera` as a process: a video file the test writes played as a live camera, a real Zenoh router on
loopback, a pymavlink sender for the vehicle's telemetry, and the agent's own ZenohCamera asking windows."""

from __future__ import annotations

import math
import re
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from comms.keys import Keys
from comms.session import open_client, open_router
from d3arc.config import load
from d3arc.geo import GeoFrame, world_origin
from uav_agent.sensing import CameraUnavailable, ZenohCamera, decode_frames

from ...comms.conftest import free_port

ROOT = Path(__file__).resolve().parents[3]
FPS, W, H, VIDEO_FRAMES = 10.0, 64, 48, 80
OVERRIDES = [f"sensing.camera_fps={FPS:g}", f"sensing.render_width_px={W}", f"sensing.render_height_px={H}"]
XYZ, ATT, GIMBAL = (30.0, -20.0, 45.0), (1.5, -2.5, 60.0), (35.0, -15.0)

pytestmark = pytest.mark.e2e


def _write_video(path: Path) -> list[np.ndarray]:
    """8 s at 10 fps, 128 x 96: each frame a grey level and a square placed by its index. Returns the
    frames as OpenCV reads the file back, at the camera's size: what the JPEGs must show."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (128, 96))
    assert writer.isOpened()
    for k in range(VIDEO_FRAMES):
        img = np.full((96, 128, 3), 30 + 2 * k, np.uint8)
        x, y = 16 * (k % 7), 16 * ((k // 7) % 5)
        img[y:y + 16, x:x + 16] = (255, 255 - 3 * k, 3 * k)
        writer.write(img)
    writer.release()
    cap, out = cv2.VideoCapture(str(path)), []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        out.append(cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA).astype(np.float32))
    assert len(out) == VIDEO_FRAMES
    return out


def _which(image: np.ndarray, video: list[np.ndarray]) -> int:
    errors = [float(np.abs(image.astype(np.float32) - ref).mean()) for ref in video]
    best = int(np.argmin(errors))
    assert errors[best] < 6.0, f"a frame that is no frame of the video (mean error {errors[best]:.1f})"
    return best


class _Udp:
    def __init__(self, port: int):
        self.sock, self.addr = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), ("127.0.0.1", port)

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)


def _send_telemetry(port: int, geo: GeoFrame, stop: threading.Event) -> None:
    """Vehicle sysid 1 at 20 Hz: its autopilot (position, attitude) and its gimbal device (compid 154)."""
    out = _Udp(port)
    autopilot = mavlink.MAVLink(out, srcSystem=1, srcComponent=1)
    gimbal = mavlink.MAVLink(out, srcSystem=1, srcComponent=154)
    lat, lon, alt = geo.to_geodetic(*XYZ)
    p, y = math.radians(-GIMBAL[0]) * 0.5, math.radians(GIMBAL[1]) * 0.5
    q = [math.cos(p) * math.cos(y), -math.sin(p) * math.sin(y), math.sin(p) * math.cos(y), math.cos(p) * math.sin(y)]
    while not stop.wait(0.05):
        autopilot.global_position_int_send(0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0, 0, 0, 0, 0)
        autopilot.attitude_send(0, *(math.radians(a) for a in ATT), 0, 0, 0)
        gimbal.gimbal_device_attitude_status_send(0, 0, 0, mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, q,
                                                  0, 0, 0, 0)
    out.sock.close()


def _camera_cmd(*args: str) -> list[str]:
    sets = [a for o in OVERRIDES for a in ("--set", o)]
    return [sys.executable, "-m", "uav_agent.camera", "--id", "0", *sets, *args]


def test_windows_of_a_video_camera_over_zenoh_stamped_with_the_telemetry(tmp_path):
    video = _write_video(tmp_path / "clip.avi")
    config = load(None, OVERRIDES)
    zport, uport = free_port(), free_port()
    router = open_router(zport)
    session = open_client(zport)
    stop = threading.Event()
    sender = threading.Thread(target=_send_telemetry, args=(uport, GeoFrame(*world_origin(config.world)), stop))
    sender.start()
    proc = subprocess.Popen(_camera_cmd("--source", str(tmp_path / "clip.avi"), "--mavlink", f"udpin:127.0.0.1:{uport}",
                                        "--zenoh-port", str(zport), "--buffer-s", "3", "--max-ahead-s", "5"),
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    base = time.monotonic()
    now = lambda: time.monotonic() - base   # the agent's WallClock: seconds since its own start  # noqa: E731
    camera = ZenohCamera(session, Keys(config.mission.name), 0, timeout_s=15.0, now=now)
    try:
        deadline = time.monotonic() + 60
        while True:   # until the process serves (it imports, opens the video, hears the telemetry)
            try:
                camera.window(now(), 1, FPS)
                break
            except CameraUnavailable as e:
                assert proc.poll() is None, proc.stderr.read()
                assert time.monotonic() < deadline, str(e)
                time.sleep(0.2)

        # Ahead: captured forward as the video plays, one file frame per period.
        t0 = now()
        frames = camera.window(t0, 10, FPS)
        images = decode_frames(frames)
        assert len(frames) == len(images) == 10 and all(img.shape == (H, W, 3) for img in images)
        which = [_which(img, video) for img in images]
        assert np.diff(which).tolist() == [1] * 9
        stamps = [f.sim_time_s for f in frames]
        assert np.diff(stamps) == pytest.approx([1 / FPS] * 9, abs=1e-6)
        assert abs(stamps[0] - t0) <= 0.5 / FPS + 0.05     # the nearest capture, on the asker's clock
        for f in frames:
            assert f.position_m == pytest.approx(XYZ, abs=0.02)
            assert f.attitude_deg == pytest.approx(ATT, abs=1e-4) and f.gimbal_deg == pytest.approx(GIMBAL, abs=1e-4)
            assert f.fire_share is None

        # Past: from the buffer, every other capture at half the rate.
        frames = camera.window(now() - 1.0, 5, FPS / 2)
        assert np.diff([_which(img, video) for img in decode_frames(frames)]).tolist() == [2] * 4
        assert np.diff([f.sim_time_s for f in frames]) == pytest.approx([2 / FPS] * 4, abs=1e-6)

        with pytest.raises(CameraUnavailable, match="before the oldest capture kept"):
            camera.window(now() - 20.0, 5, FPS)
        with pytest.raises(CameraUnavailable, match="at most 5 s ahead"):
            camera.window(now() + 100.0, 5, FPS)
        # The video ends: a window after it is refused, saying so, while the process goes on.
        deadline = time.monotonic() + 30
        while True:
            try:
                camera.window(now(), 2, FPS)
            except CameraUnavailable as e:
                if f"ended after {VIDEO_FRAMES} frames" in str(e):
                    break
            assert time.monotonic() < deadline, "the video's end was never reported"
            time.sleep(0.3)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stop.set()
        sender.join()
        session.close()
        router.close()


@pytest.mark.parametrize("source, words", [
    ("missing.avi", "is neither a camera"),
    ("junk.avi", "could not be opened|gave no frame"),
    ("57", "camera '57' could not be opened|did not open"),
])
def test_a_camera_that_cannot_be_opened_exits_2_with_one_line(tmp_path, source, words):
    (tmp_path / "junk.avi").write_bytes(b"this is not a video" * 100)
    run = subprocess.run(_camera_cmd("--source", source, "--mavlink", f"udpin:127.0.0.1:{free_port()}",
                                     "--open-timeout-s", "5"),
                         cwd=tmp_path, capture_output=True, text=True, timeout=60,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "OPENCV_LOG_LEVEL": "OFF"})
    assert run.returncode == 2, run.stderr
    line = [ln for ln in run.stderr.splitlines() if ln.startswith("uav-camera: ")]
    assert len(line) == 1 and re.search(words, line[0]), run.stderr
