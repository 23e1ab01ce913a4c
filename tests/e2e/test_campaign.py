"""``d3arc campaign`` through the real command: Dask distributed on loopback, every mission the full
stack of ``d3arc run`` (flight-sim in lockstep, rc-station, uav-agents, MAVLink and Zenoh)."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
# The small campaign: 2 robots, 60 s missions.
SMALL = ["--set", "mission.robots=2", "--set", "mission.time_limit_s=60"]


def campaign_cmd(out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "launcher.cli", "campaign", "--out", str(out), "-q", *args]


def run_campaign(out: Path, env: dict, *args: str, timeout_s: float = 400.0) -> subprocess.CompletedProcess:
    return subprocess.run(campaign_cmd(out, *args), cwd=ROOT, env={**os.environ, **env}, capture_output=True,
                          text=True, timeout=timeout_s)


def lines(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "campaign.jsonl").read_text().splitlines()]


def test_a_campaign_of_four_missions_on_two_local_workers(tmp_path, stub_env):
    out = tmp_path / "c"
    run = run_campaign(out, stub_env, "--missions", "2", "--vary", "mission.strategy=random,ch-rbs", *SMALL,
                       "--workers", "2")
    assert run.returncode == 0, run.stdout + run.stderr
    recs = lines(out)
    assert sorted(r["id"] for r in recs) == ["strategy-ch-rbs_s0000", "strategy-ch-rbs_s0001",
                                             "strategy-random_s0000", "strategy-random_s0001"]
    assert all(r["status"] == "ok" for r in recs), recs
    # Both workers took missions: two ran at once.
    assert len({r["worker"] for r in recs}) == 2
    for r in recs:
        folder = out / "missions" / r["id"]
        summary = json.loads((folder / "summary.json").read_text())
        assert r["metrics"]["mscs"] == summary["mscs"] and summary["seed"] == r["seed"]
        assert summary["strategy"] == r["setup"]["mission.strategy"]
        assert not list(folder.glob("*.tlog"))  # tlogs only with --tlogs
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == 4 and {row["mission.strategy"] for row in rows} == {"random", "ch-rbs"}
    assert "mission.strategy=random" in run.stdout and "missions/h" in run.stdout
    # Run again: nothing left to do, nothing written twice.
    again = run_campaign(out, stub_env, "--missions", "2", "--vary", "mission.strategy=random,ch-rbs", *SMALL,
                         "--workers", "2")
    assert again.returncode == 0 and "4 already recorded, 0 to run" in again.stderr
    assert len(lines(out)) == 4


def test_a_mission_on_a_persistent_stack_is_the_same_mission_as_d3arc_run(tmp_path, stub_env, e2e):
    out = tmp_path / "c"
    # d3arc with the shipped networks: the one e2e path that runs them (the stub CNN, the real RFNNs).
    run = run_campaign(out, stub_env, "--missions", "2", "--first-seed", "4", *SMALL, "--set", "mission.strategy=d3arc")
    assert run.returncode == 0, run.stdout + run.stderr
    recs = {r["id"]: r for r in lines(out)}
    # Seed 5 ran second on the worker's stack, after seed 4: the same stack process, its second mission.
    assert recs["s0005"]["stack"]["pid"] == recs["s0004"]["stack"]["pid"]
    assert recs["s0005"]["stack"]["mission"] == 2, recs
    alone = tmp_path / "alone"
    e2e.d3arc_run(alone, ["mission.robots=2", "mission.time_limit_s=60", "mission.seed=5", "mission.strategy=d3arc"],
                  stub_env)
    assert (out / "missions" / "s0005" / "mission.jsonl").read_bytes() == (alone / "mission.jsonl").read_bytes()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_stopped_campaign_goes_on_where_it_stopped(tmp_path, stub_env, sig):
    out = tmp_path / "c"
    args = ["--missions", "4", "--set", "mission.robots=2", "--set", "mission.time_limit_s=30"]
    proc = subprocess.Popen(campaign_cmd(out, *args), cwd=ROOT, env={**os.environ, **stub_env},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    records = out / "campaign.jsonl"
    deadline = time.monotonic() + 300
    while not (records.exists() and records.read_text().count("\n") >= 1):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "no mission finished"
        time.sleep(0.2)
    t0 = time.monotonic()
    proc.send_signal(sig)
    output, _ = proc.communicate(timeout=60)
    if sig != signal.SIGKILL:
        assert proc.returncode == 130, output
        assert time.monotonic() - t0 < 30, output
        assert "interrupted" in output
    done_before = {r["id"] for r in lines(out)}
    assert 1 <= len(done_before) < 4
    run = run_campaign(out, stub_env, *args)
    assert run.returncode == 0, run.stdout + run.stderr
    recs = lines(out)
    ids = [r["id"] for r in recs]
    assert sorted(ids) == ["s0000", "s0001", "s0002", "s0003"], ids  # each once
    assert all(r["status"] == "ok" for r in recs), recs
    # No mission of the first runner outlived it.
    assert not any((out / "missions" / i / ".running").exists() for i in ids)


def test_a_failing_mission_is_recorded_with_its_error(tmp_path, stub_env):
    out = tmp_path / "c"
    # Two wall seconds are not enough for a mission to start: d3arc run gives up and exits 1.
    run = run_campaign(out, stub_env, "--missions", "1", *SMALL, "--wall-limit", "2")
    assert run.returncode == 0, run.stdout + run.stderr
    (rec,) = lines(out)
    assert rec["status"] == "failed"
    assert "exited with status 1" in rec["error"] and rec["log_tail"], rec
    assert "s0000 failed" in run.stderr
    # --retry-failed runs it again (here with the time it needs) and its new record is the one kept.
    again = run_campaign(out, stub_env, "--missions", "1", *SMALL, "--retry-failed")
    assert again.returncode == 0, again.stdout + again.stderr
    recs = lines(out)
    assert [r["status"] for r in recs] == ["failed", "ok"]
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [row["status"] for row in rows] == ["ok"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_campaign_on_a_scheduler_and_worker_started_apart(tmp_path, stub_env):
    port = _free_port()
    env = {**os.environ, **stub_env}
    bindir = Path(sys.executable).parent
    sched = subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([str(bindir / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--host", "127.0.0.1",
                               "--nthreads", "2", "--resources", "CPU=4", "--no-dashboard"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = tmp_path / "c"
        # One worker with two threads: two missions at once, each on a stack of its own.
        run = run_campaign(out, stub_env, "--missions", "2", *SMALL, "--set", "mission.robots=1",
                           "--address", f"tcp://127.0.0.1:{port}")
        assert run.returncode == 0, run.stdout + run.stderr
        recs = lines(out)
        assert len(recs) == 2 and all(r["status"] == "ok" and r["worker"].startswith("tcp://127.0.0.1:")
                                      for r in recs), recs
        assert len({r["worker"] for r in recs}) == 1 and len({r["stack"]["pid"] for r in recs}) == 2, recs
    finally:
        for p in (worker, sched):
            p.send_signal(signal.SIGINT)
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
