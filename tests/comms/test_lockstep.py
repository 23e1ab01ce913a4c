"""Three OS processes in lockstep over real Zenoh on loopback: a participant made slow in wall time (and
a lagging second channel) leaves every simulated-time result unchanged."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import free_port

ACTOR = Path(__file__).with_name("lockstep_actor.py")
ROOT = Path(__file__).resolve().parents[2]


def run_mission(tmp: Path, slow: bool) -> tuple[dict, float]:
    zport, uport = free_port(), free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = {r: tmp / f"{r}-{int(slow)}.json" for r in ("master", "uav", "rc")}
    procs = []
    t0 = time.monotonic()
    try:
        def start(role):
            p = subprocess.Popen([sys.executable, str(ACTOR), role, str(zport), str(uport), str(out[role]),
                                  "1" if slow else "0"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
            procs.append(p)
            return p

        master = start("master")
        assert master.stdout.readline().strip() == "ready", master.stderr.read()
        start("uav"), start("rc")
        for p in procs:
            p.wait(timeout=45)
        for p in procs:
            assert p.returncode == 0, p.stderr.read()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return {r: json.loads(path.read_text()) for r, path in out.items()}, time.monotonic() - t0


def test_slow_participant_changes_nothing_in_simulated_time(tmp_path):
    fast, wall_fast = run_mission(tmp_path, slow=False)
    slow, wall_slow = run_mission(tmp_path, slow=True)
    # The slow run did take longer in wall time (6 x 0.15 s of "CNN" and 6 x 0.05 s of channel lag).
    assert wall_slow > wall_fast + 0.8 or wall_slow > 1.5
    assert fast == slow
    # ... and something happened: the windows went over a link whose rate changed as the vehicle moved.
    windows = [e for e in fast["rc"] if e[0] == "window"]
    assert [w[1] for w in windows] == [0, 2, 4] and all(w[3] == 33 for w in windows)
    rates = {round(r[5]) for r in fast["master"]["records"] if r[3] == 33 * 519_000}
    assert len(rates) == 3
    ticks = [e for e in fast["rc"] if e[0] == "tick"]
    assert [t[1] for t in ticks] == pytest.approx(list(range(1, len(ticks) + 1)))
