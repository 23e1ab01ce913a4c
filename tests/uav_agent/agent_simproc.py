"""Start the real ``flight-sim`` process on loopback ports of this test folder's own, and always stop it."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def flight_sim(tmp_path, *args: str, base_port: int, listen_port: int, speed: float = 1.0):
    log_path = tmp_path / "flight-sim.log"
    log = open(log_path, "wb")
    cmd = [sys.executable, "-m", "flight_sim.cli", "--speed", str(speed), "--base-port", str(base_port),
           "--listen-port", str(listen_port), "--gcs-port", "0", "--no-tlog", *args]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    try:
        time.sleep(0.3)
        if proc.poll() is not None:
            log.close()
            raise RuntimeError("flight-sim exited at start:\n" + log_path.read_text(errors="replace"))
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        log.close()
