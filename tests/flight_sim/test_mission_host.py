"""flight-sim --lockstep as a process with two clock participants of this test: the mission clock, the
camera queryable and a clean stop, without agents or an RC."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def _free_tcp() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def host(tmp_path):
    from launcher.ports import pick_ports

    ports = pick_ports(1)
    zport = _free_tcp()
    log = open(tmp_path / "flight-sim.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "flight_sim.cli", "--lockstep", "--vehicles", "1",
                             "--set", "mission.robots=1", "--zenoh-port", str(zport), "--base-port",
                             str(ports["base"]), "--listen-port", str(ports["listen"]), "--gcs-port", "0",
                             "--no-tlog"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert proc.poll() is None, (tmp_path / "flight-sim.log").read_text()
            try:
                socket.create_connection(("127.0.0.1", zport), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.1)
        yield proc, zport, tmp_path / "flight-sim.log"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        log.close()


def test_lockstep_clock_and_camera_window(host):
    import cv2

    from comms.clock import ClockStopped, LockstepClock
    from comms.keys import Keys
    from comms.messages import OffloadBatch, decode_strict
    from comms.session import open_client

    proc, port, log_path = host
    keys = Keys("default")
    session = open_client(port)
    rc, uav = LockstepClock(session, keys, "rc"), LockstepClock(session, keys, "uav/0")

    def rc_loop():
        try:
            while True:
                rc.sleep(1.0)
        except ClockStopped:
            pass

    threading.Thread(target=rc_loop, daemon=True).start()
    try:
        uav.sleep(5.0)
        assert uav.now() == pytest.approx(5.0)
        replies = list(session.get(f"{keys.frames(0)}?t0=2.000000;n=33;fps=11", timeout=60))
        assert len(replies) == 1 and replies[0].ok is not None
        batch = decode_strict(replies[0].ok.payload.to_bytes())
        assert isinstance(batch, OffloadBatch) and len(batch.frames) == 33
        times = [f.sim_time_s for f in batch.frames]
        assert times == pytest.approx([2.0 + i / 11 for i in range(33)])
        img = cv2.imdecode(np.frombuffer(batch.frames[0].jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (90, 160, 3)
        f0 = batch.frames[0]
        assert f0.gimbal_deg == (0.0, 0.0) and 0.0 <= f0.fire_share <= 1.0
        # The vehicle stands on the ground near the base station: the camera just above it.
        assert 0 < f0.position_m[2] < 165
        bad = list(session.get(f"{keys.frames(0)}?t0=x;n=33;fps=11", timeout=30))
        assert bad and bad[0].ok is None and b"t0=<s>" in bad[0].err.payload.to_bytes()
        uav.sleep(65.0)
    finally:
        uav.close()
        rc.close()
        session.close()
    assert proc.wait(30) == 0, log_path.read_text()[-2000:]
    assert "mission clock stopped" in log_path.read_text()


RC_ACTOR = """
import sys, time
from comms.clock import LockstepClock, ClockStopped
from comms.keys import Keys
from comms.session import open_client
clock = LockstepClock(open_client(int(sys.argv[1])), Keys("default"), "rc")
try:
    while True:
        clock.sleep(1.0)
        print(f"{clock.now():.3f}", flush=True)
except ClockStopped:
    pass
"""


def test_a_participant_that_died_rejoins_when_it_comes_back(host, tmp_path):
    from comms.clock import LockstepClock
    from comms.keys import Keys
    from comms.session import open_client

    proc, port, log_path = host
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def start_rc(name):
        out = open(tmp_path / name, "w")
        return subprocess.Popen([sys.executable, "-c", RC_ACTOR, str(port)], cwd=ROOT, env=env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True), tmp_path / name

    session = open_client(port)
    uav = LockstepClock(session, Keys("default"), "uav/0")
    first, first_out = start_rc("rc1.out")
    second = None
    try:
        uav.sleep(5.0)
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(10)
        uav.sleep(10.0)              # time goes on without the dead RC
        assert "rc vanished" in log_path.read_text()
        second, second_out = start_rc("rc2.out")
        uav.sleep(30.0)              # and the new one is granted time again
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not second_out.read_text().strip():
            time.sleep(0.2)
        times = [float(x) for x in second_out.read_text().split()]
        assert times and times[-1] > 10.0, second_out.read_text()
        assert "rc is back" in log_path.read_text()
    finally:
        uav.close()
        session.close()
        for p in (first, second):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
