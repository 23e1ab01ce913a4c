"""End-to-end missions through ``d3arc run``: real flight-sim, rc-station and uav-agent processes on
loopback, MAVLink and Zenoh. Every role runs with the seeded untrained detector of ``stub_weights.py``:
these tests check the processes and wires, and the scenario hooks below rely on its known confidence
(SCS about 0.4995 on every window), not on what a trained CNN would see."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent

# The 2-robot 60 s mission.
MISSION_S = 60.0

# The stub detector's SCS is just under 0.5: a CFA threshold of 0.45 makes every first window a call.
# With both heuristic thresholds at 0 both ratios always clear them, so ch-rbs draws offload or onboard
# at random on every task (H-RBS's rule, docs/design.md#h-rbs-offload-rule): both kinds of detection within a few tasks.
CFA_SCENARIO = [f"mission.time_limit_s={MISSION_S:g}", "d3arc.eta_cfa=0.45",
                "heuristic.transmission_threshold=0.0", "heuristic.processing_threshold=0.0"]


@pytest.fixture(scope="session")
def stub_env(tmp_path_factory) -> dict[str, str]:
    sys.path.insert(0, str(HERE))
    from stub_weights import write_stub_weights

    folder = write_stub_weights(tmp_path_factory.mktemp("weights"))
    path = os.pathsep.join(p for p in (str(HERE / "stub_site"), os.environ.get("PYTHONPATH", "")) if p)
    return {"PYTHONPATH": path, "D3ARC_TEST_WEIGHTS_DIR": str(folder)}


def d3arc_run(out: Path, overrides: list[str], env: dict[str, str], *extra: str, wall_limit_s: float = 150.0,
              timeout_s: float = 200.0, default_strategy: bool = False) -> subprocess.CompletedProcess:
    """``d3arc run`` as a user types it; on a timeout it is sent SIGTERM, which stops every role.

    These tests check the processes and wires with the heuristic ``ch-rbs`` (its offload rule is what
    CFA_SCENARIO steers), unless they name a strategy or ask for the scenario's default."""
    if not default_strategy and not any(o.startswith("mission.strategy=") for o in overrides):
        overrides = ["mission.strategy=ch-rbs", *overrides]
    cmd = [sys.executable, "-m", "launcher.cli", "run", "--out", str(out), "--wall-limit", str(wall_limit_s), *extra]
    for o in overrides:
        cmd += ["--set", o]
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        stdout, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        stdout, _ = proc.communicate(timeout=60)
        pytest.fail(f"d3arc run did not finish within {timeout_s:.0f} s:\n{stdout[-4000:]}")
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, "")


def records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "mission.jsonl").read_text().splitlines() if line.strip()]


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="session")
def cfa_mission(tmp_path_factory, stub_env):
    """The 2-robot mission every scenario test below reads: offloads, onboard detections, CFA."""
    out = tmp_path_factory.mktemp("cfa-mission")
    result = d3arc_run(out, CFA_SCENARIO, stub_env)
    return out, result


@pytest.fixture(scope="session")
def e2e():
    """The helpers above, for the tests (a fixture, so that no test imports this file by name)."""
    return SimpleNamespace(ROOT=ROOT, CFA_SCENARIO=CFA_SCENARIO, MISSION_S=MISSION_S, d3arc_run=d3arc_run,
                           records=records, summary=summary)
