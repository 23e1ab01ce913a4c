"""Start the real ``flight-sim`` process for end-to-end tests and always stop it."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


@contextlib.contextmanager
def flight_sim(tmp_path, *args: str, base_port: int, listen_port: int, speed: float = 1.0,
               gcs_port: int = 0, gcs_bind_port: int = 0):
    log = open(tmp_path / "flight-sim.log", "wb")
    cmd = [sys.executable, "-m", "flight_sim.cli", "--speed", str(speed), "--base-port", str(base_port),
           "--listen-port", str(listen_port), "--gcs-port", str(gcs_port), "--tlog-dir", str(tmp_path / "tlogs"),
           *args]
    if gcs_bind_port:
        cmd += ["--gcs-bind-port", str(gcs_bind_port)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        time.sleep(0.3)
        if proc.poll() is not None:
            log.close()
            raise RuntimeError("flight-sim exited at start:\n" + (tmp_path / "flight-sim.log").read_text())
        yield proc
    finally:
        stop_process(proc, signal.SIGTERM)
        log.close()


def stop_process(proc: subprocess.Popen, sig=None, grace: float = 5.0) -> None:
    """Ask a child to stop (``sig``, or just wait when None), then kill it if it has not within ``grace`` s."""
    if proc.poll() is None and sig is not None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=grace)


def log_text(tmp_path) -> str:
    p = tmp_path / "flight-sim.log"
    return p.read_text(errors="replace") if p.exists() else ""


def run_client(tmp_path, client, timeout: float, *args: str, **kw):
    """Start flight-sim (``args``, ``kw`` as ``flight_sim``), run the coroutine ``client()`` against it
    within ``timeout`` s and return its result; on a failure print the tail of flight-sim's log."""
    with flight_sim(tmp_path, *args, **kw):
        try:
            return asyncio.run(asyncio.wait_for(client(), timeout))
        except BaseException:
            print(log_text(tmp_path)[-4000:])
            raise
