"""``uav-agent`` as a process: what it says and returns before anything flies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def agent(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uav_agent", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_help_names_every_option():
    out = agent("--help").stdout
    for option in ("--id", "--autopilot", "--flavour", "--scenario", "--set", "--clock", "--rc-position"):
        assert option in out


def test_robot_index_outside_the_mission_is_a_configuration_error():
    run = agent("--id", "5", "--set", "mission.robots=2")
    assert run.returncode == 1 and "outside 0..1" in run.stderr


def test_bad_override_is_a_configuration_error():
    run = agent("--id", "0", "--set", "mission.altitude_m=-3")
    assert run.returncode == 1 and "mission.altitude_m" in run.stderr


def test_missing_onboard_weights_stop_the_agent_before_it_connects():
    import detectors

    if detectors.weights_path("full").is_file() and detectors.weights_path("quantized").is_file():
        pytest.skip("the trained weights are there")
    # No autopilot on this port: the agent must fail on its weights at once, not after a connect timeout.
    run = agent("--id", "0", "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3 and "weights" in run.stderr


def test_d3arc_strategy_without_trained_networks_refuses_to_start():
    run = agent("--id", "0", "--set", "mission.strategy=d3arc", "--models", "/nonexistent",
                "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3


def test_a_robot_network_of_another_layout_refuses_to_start(tmp_path):
    from d3arc.decision import rfnn

    rfnn.save(rfnn.build(11, [32], 0.1), tmp_path / rfnn.FILE_NAMES["robot"], "robot")
    run = agent("--id", "0", "--set", "mission.strategy=d3ar", "--models", str(tmp_path),
                "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3
    assert f"{tmp_path}/rfnn-robot.pt is a robot RFNN of 11 inputs and layers [32]" in run.stdout + run.stderr
