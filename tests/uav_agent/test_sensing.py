"""The onboard CNNs' own account of what they cost this machine, and the benchmark's reading of it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

from comms.messages import Frame
from uav_agent.sensing import OnboardDetectors

ROOT = Path(__file__).resolve().parents[2]


def _frames(n: int) -> list[Frame]:
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        ok, jpeg = cv2.imencode(".jpg", rng.integers(0, 256, (90, 160, 3), dtype=np.uint8))
        assert ok
        out.append(Frame(jpeg=jpeg.tobytes(), sim_time_s=i / 11.0, position_m=(0.0, 0.0, 20.0),
                         attitude_deg=(0.0, 0.0, 0.0), gimbal_deg=(30.0, 0.0)))
    return out


def _bench():
    spec = importlib.util.spec_from_file_location("mission_bench", ROOT / "benchmarks" / "mission_bench.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_windows_and_cpu_of_each_model_are_counted_and_read_back_by_the_benchmark(tmp_path):
    onboard = OnboardDetectors(cap=None)
    assert onboard.usage() == "onboard CNN: 0 windows (none), 0.00 s CPU"
    frames = _frames(4)
    onboard.detect("quantized", frames)
    onboard.detect("full", frames)
    onboard.detect("full", frames)
    assert dict(onboard.windows) == {"full": 2, "quantized": 1}
    assert onboard.cpu_s > 0.0      # three windows of real inference on this thread
    line = onboard.usage()
    assert line.startswith("onboard CNN: 3 windows (2 full, 1 quantized), ")

    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "uav-agent-0.log").write_text(f"x uav/0 INFO uav_agent: mission over (terminate (success)); {line}\n")
    (logs / "uav-agent-1.log").write_text("x uav/1 INFO uav_agent: mission over (terminate (success)); "
                                          "onboard CNN: 5 windows (5 quantized), 1.25 s CPU\n")
    (logs / "uav-agent-2.log").write_text("x uav/2 ERROR uav_agent: robot 2 is out of the mission: crashed\n")
    windows, cpu = _bench().onboard_cnn_usage(logs)
    assert windows == 8
    assert cpu == pytest.approx(round(onboard.cpu_s, 2) + 1.25)
