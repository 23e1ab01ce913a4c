"""The mission's camera worker: a forked process that renders exactly what the camera renders here."""

import os
import socket

import pytest

from flight_sim.camera import Camera, CameraPose
from flight_sim.camera.worker import RenderError, RenderWorker, render_window
from flight_sim.world import World


@pytest.fixture(scope="module")
def cameras():
    world = World.flat(size=(200, 200, 100), fire_at=(100, 130))
    return [Camera(world, 160, 90, 90, seed=3), Camera(world, 160, 90, 90, seed=4)]


POSE = CameraPose(100, 60, 20, 0.0, 10.0)


def test_the_worker_renders_the_very_frames_of_the_camera_in_this_process(cameras):
    worker = RenderWorker(cameras, warm_up=POSE)
    try:
        assert worker.pid != os.getpid()
        here = render_window(cameras[1], POSE, 2.0, 3, 11.0)
        there, render_s, render_cpu_s = worker.render(1, POSE, 2.0, 3, 11.0)
        assert there == here      # the same JPEG bytes, times and fire shares
        assert [t for _, t, _ in there] == pytest.approx([2.0, 2.0 + 1 / 11, 2.0 + 2 / 11])
        assert there[0][2] > 0.0   # the fire is in view
        assert render_s > 0.0 and render_cpu_s > 0.0   # the child's own rendering time comes back
        # Another camera, another noise seed: another picture.
        assert worker.render(0, POSE, 2.0, 1, 11.0)[0][0][0] != there[0][0]
    finally:
        worker.close()


def test_a_bad_request_is_refused_with_its_reason_and_the_worker_goes_on(cameras):
    worker = RenderWorker(cameras)
    try:
        with pytest.raises(RenderError, match="no camera 5"):
            worker.render(5, POSE, 0.0, 1, 11.0)
        with pytest.raises(RenderError, match="ValueError"):
            worker.render(0, CameraPose(100, 60, 20, 0.0, 95.0), 0.0, 1, 11.0)   # tilt outside 0..90
        assert len(worker.render(0, POSE, 0.0, 2, 11.0)[0]) == 2
    finally:
        worker.close()


def test_closing_ends_the_child_and_later_requests_say_so(cameras):
    worker = RenderWorker(cameras)
    pid = worker.pid
    worker.close()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)      # reaped: the child has ended
    with pytest.raises(RenderError, match="closed"):
        worker.render(0, POSE, 0.0, 1, 11.0)
    worker.close()   # twice is fine


def test_the_child_does_not_keep_the_parents_sockets(cameras):
    # The simulator's MAVLink ports must be free again once flight-sim closes them, child or not.
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    worker = RenderWorker(cameras, close_fds=(sock.fileno(),))
    try:
        worker.render(0, POSE, 0.0, 1, 11.0)   # the child is up and past closing them
        sock.close()
        again = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        again.bind(("127.0.0.1", port))        # would fail with EADDRINUSE if the child held it
        again.close()
    finally:
        worker.close()
