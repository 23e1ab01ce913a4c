"""Nothing of a mission outlives its supervisor: ``d3arc run`` killed with SIGKILL (no chance to stop
anything) takes flight-sim, the RC and the agents with it, through their parent-death signals."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]


def _processes_writing_into(folder: Path) -> list[int]:
    """Processes whose command line names ``folder`` (every role of the mission does)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                if str(folder).encode() in f.read():
                    found.append(int(entry))
        except OSError:
            continue
    return found


def test_roles_end_when_d3arc_run_is_killed(tmp_path, stub_env):
    out = tmp_path / "m"
    cmd = [sys.executable, "-m", "launcher.cli", "run", "-q", "--out", str(out), "--set", "mission.robots=2",
           "--set", "mission.time_limit_s=600", "--set", "mission.strategy=ch-rbs"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, **stub_env}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        # Until the mission is under way: flight-sim, the RC and both agents started (and forked ones too).
        while not ((out / "mission.jsonl").is_file() and (out / "mission.jsonl").read_text().count("\n") >= 2):
            assert proc.poll() is None and time.monotonic() < deadline, "the mission did not start"
            time.sleep(0.2)
        roles = _processes_writing_into(out)
        assert len(roles) >= 4, roles          # flight-sim, rc-station, two agents
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    deadline = time.monotonic() + 30
    while (left := _processes_writing_into(out)) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid in left:                            # do not leave them to the next test
        os.kill(pid, signal.SIGKILL)
    assert not left, f"still running after d3arc run was killed: {left}"
