"""pymavlink and MAVProxy against the real ``flight-sim`` process: connect, list parameters, arm, take off."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config import Config
from flight_sim.autopilot.params import px4_params

from ..harness import Client
from .simproc import ROOT, flight_sim, log_text, stop_process


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_pymavlink_connect_params_arm_takeoff(tmp_path):
    base = 27540
    with flight_sim(tmp_path, "--vehicles", "1", base_port=base, listen_port=base + 40, speed=3.0):
        c = Client(base)
        try:
            hb = c.wait("HEARTBEAT", 10)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
            c.drain()
            c.mav.param_request_list_send(1, 1)
            first = c.wait("PARAM_VALUE", 5)
            names = {first.param_id}
            while len(names) < first.param_count:
                names.add(c.wait("PARAM_VALUE", 5).param_id)
            assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "COM_OF_LOSS_T"} <= names
            c.drain()
            c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 6.0, mavlink.MAV_PARAM_TYPE_REAL32)
            c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT" and m.param_value == 6.0)
            deadline = time.monotonic() + 15
            # the estimator needs a moment after start
            while c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < deadline, "arming refused"
                time.sleep(0.3)
            assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7) == mavlink.MAV_RESULT_ACCEPTED
            c.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 5500)
            hb = c.wait("HEARTBEAT", 5, fresh=True)
            assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        except BaseException:
            print(log_text(tmp_path)[-3000:])
            raise
        finally:
            c.close()


def _mavproxy() -> str | None:
    exe = Path(sys.executable).with_name("mavproxy.py")
    return str(exe) if exe.exists() else shutil.which("mavproxy.py")


@pytest.mark.e2e
@pytest.mark.timeout(90)
def test_mavproxy_connect_params_arm_takeoff(tmp_path):
    exe = _mavproxy()
    if exe is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    base, gcs = 27640, 27650
    with flight_sim(tmp_path, "--vehicles", "1", base_port=base, listen_port=base + 40, speed=2.0,
                    gcs_port=gcs, gcs_bind_port=base + 60):
        watch = Client(gcs)     # sees the vehicle independently of MAVProxy, on the GCS port
        out = open(tmp_path / "mavproxy.log", "wb")
        mp = subprocess.Popen([sys.executable, exe, f"--master=udpin:127.0.0.1:{base}", "--no-state"],
                              stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path,
                              env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            def text():
                return (tmp_path / "mavproxy.log").read_text(errors="replace")

            def until(what, timeout):
                end = time.monotonic() + timeout
                while time.monotonic() < end:
                    if what in text():
                        return
                    time.sleep(0.2)
                raise AssertionError(f"MAVProxy never printed {what!r}:\n{text()[-3000:]}")

            until(f"Received {len(px4_params(Config()))} parameters", 30)    # the whole list
            for cmd in ("param set MIS_TAKEOFF_ALT 5", "arm throttle"):
                mp.stdin.write((cmd + "\n").encode())
                mp.stdin.flush()
                time.sleep(0.5)
            until("COMPONENT_ARM_DISARM: ACCEPTED", 15)
            # MAVProxy sends the altitude as param7, which PX4 reads as AMSL: 30 m is below home, so PX4
            # climbs to MIS_TAKEOFF_ALT and says so
            mp.stdin.write(b"takeoff 30\n")
            mp.stdin.flush()
            until("NAV_TAKEOFF: ACCEPTED", 15)
            until("Using minimum takeoff altitude: 5.00 m", 15)
            watch.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 4500)
        finally:
            watch.close()
            try:
                mp.stdin.write(b"exit\n")
                mp.stdin.close()
            except OSError:
                pass
            stop_process(mp)
            out.close()


@pytest.mark.e2e
@pytest.mark.timeout(60)
def test_real_time_is_kept_from_the_first_frame(tmp_path):
    """A fresh flight-sim at 1x keeps real time from its start: the compiled kernels load before the
    clock starts (they took ~0.5 s at the first LiDAR cast and flight-sim warned that it could not
    keep real time, on a machine doing nothing else)."""
    base = 27740
    cmd = [sys.executable, "-m", "flight_sim.cli", "--vehicles", "1", "--duration", "2", "--no-tlog",
           "--base-port", str(base), "--listen-port", str(base + 40), "--gcs-port", "0"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=50)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "simulated 2.0 s" in out.stderr, out.stderr[-2000:]
    assert "cannot keep" not in out.stderr, out.stderr[-2000:]
