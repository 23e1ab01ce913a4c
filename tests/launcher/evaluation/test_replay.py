"""``d3arc replay`` on a synthetic mission folder: where the records put each robot over time, the
camera footprint, and a GIF whose frames show the map and the track flown so far."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from d3arc.config import dumps, load
from launcher.cli import main
from launcher.evaluation import replay
from launcher.evaluation.replay import ROBOT_COLOURS, Mission, Renderer, build_tracks, footprint, pose_at

SCENARIO = ["mission.robots=2", "mission.seed=3", "mission.fire_site=0", "mission.base_station_site=0",
            "mission.time_limit_s=60"]
NORTH_M = 50.0


def _report(t, robot, task_k, position, *, yaw=0.0, tilt=90.0, scs=0.0, decision="", motion=0.0, sensing=0.0,
            computation=0.0, transmission=0.0, in_cfa=False, k=1):
    return {"type": "report", "t": t, "k": k, "robot": robot, "task_k": task_k, "decision": decision, "scs": scs,
            "position": list(position), "yaw_deg": yaw, "tilt_deg": tilt, "region": [0, 0, 0], "motion_s": motion,
            "sensing_s": sensing, "computation_s": computation, "transmission_s": transmission, "in_cfa": in_cfa,
            "fire_share_max": None}


def write_mission(folder: Path) -> dict:
    """Robot 0 flies 50 m north (8 s), senses and computes, calls for aid, then offloads a window from
    20 m east; robot 1 answers the call with its next task. Returns the positions used and the records."""
    from flight_sim.world.world import World

    config = load(None, SCENARIO)
    bs = World.from_config(config).base_station
    p0 = bs + np.array([5.0, 5.0, 20.0])
    p1 = p0 + np.array([0.0, NORTH_M, 0.0])
    p2 = p1 + np.array([20.0, 0.0, 0.0])
    q0 = p0 + np.array([-30.0, -30.0, 0.0])
    q1 = q0 + np.array([10.0, 20.0, 0.0])
    q2 = q1 + np.array([0.0, 30.0, 0.0])
    recs = [
        {"type": "mission_start", "t": 0.0, "mission": "default", "strategy": "d3arc", "seed": 3, "robots": 2,
         "limited": [1], "time_limit_s": 60.0, "eta_min": 0.75},
        _report(10.0, 0, 0, p0), _report(10.0, 1, 0, q0),
        {"type": "command", "t": 10.0, "k": 1, "robot": 0, "kind": "move", "target": list(p1)},
        {"type": "command", "t": 10.0, "k": 1, "robot": 1, "kind": "move", "target": list(q1)},
        {"type": "timestep", "k": 1, "t_start": 10.0, "t_end": 25.0, "eta_k": 0.0},
        _report(25.0, 0, 1, p1, yaw=90.0, tilt=30.0, scs=0.55, decision="full", motion=8.0, sensing=3.0,
                computation=4.0, k=2),
        {"type": "cfa", "t": 25.0, "sender": 0, "task_k": 1, "position": list(p1), "yaw_deg": 90.0,
         "confidence": 0.55, "relayed_to": [], "active": True},
        {"type": "command", "t": 25.0, "k": 2, "robot": 0, "kind": "move", "target": list(p2)},
        {"type": "timestep", "k": 2, "t_start": 25.0, "t_end": 40.0, "eta_k": 0.55},
        _report(26.0, 1, 1, q1, scs=0.2, decision="quantized", motion=10.0, sensing=3.0, computation=3.0, k=2),
        # Robot 1 heard the call: its next task flies toward it (a call-for-aid step, no command).
        _report(40.0, 1, 2, q2, scs=0.3, decision="quantized", motion=8.0, sensing=1.5, computation=4.5,
                in_cfa=True, k=3),
        {"type": "remote_detection", "t": 39.5, "robot": 0, "task_k": 2, "frames": 33, "scs": 0.8, "raw_scs": 0.8,
         "capped": False, "fire_share_max": 0.1},
        _report(40.0, 0, 2, p2, yaw=90.0, tilt=45.0, scs=0.8, decision="offload", motion=6.0, sensing=3.0,
                transmission=6.0, k=3),
        {"type": "timestep", "k": 3, "t_start": 40.0, "t_end": 45.0, "eta_k": 0.8},
        {"type": "mission_end", "t": 45.0, "reason": "success", "success": True, "completed_by": 0, "k": 3,
         "t_first": 10.0, "regions_visited": 2, "robots": {}},
    ]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.toml").write_text(dumps(config), encoding="utf-8")
    (folder / "mission.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs), encoding="utf-8")
    (folder / "summary.json").write_text(json.dumps({"success": True, "false_positive": False}), encoding="utf-8")
    return {"p0": p0, "p1": p1, "p2": p2, "q0": q0, "q1": q1, "q2": q2, "records": recs}


@pytest.fixture
def mission(tmp_path):
    folder = tmp_path / "mission"
    return folder, write_mission(folder)


def test_a_robot_moves_for_its_motion_time_then_holds_while_it_senses_and_computes(mission):
    _, m = mission
    track = build_tracks(m["records"])[0]
    assert pose_at(track, 9.0) is None                      # before its first report
    half = pose_at(track, 14.0)                             # 4 of its 8 s of movement
    assert half.phase.kind == "move" and half.phase.target == list(m["p1"])
    assert np.allclose(half.position, (m["p0"] + m["p1"]) / 2) and half.yaw_deg == pytest.approx(45.0)
    sensing = pose_at(track, 19.0)
    assert sensing.phase.kind == "sense" and np.allclose(sensing.position, m["p1"])
    assert pose_at(track, 23.0).phase.kind == "compute"
    assert pose_at(track, 37.0).phase.kind == "transmit"    # the offloaded window's 6 s
    after = pose_at(track, 44.0)
    assert after.phase is None and np.allclose(after.position, m["p2"])


def test_the_camera_footprint_on_the_ground():
    # Straight down from 30 m with a 90 degree horizontal view at 16:9: 60 m by 33.75 m.
    corners = footprint((100.0, 200.0, 30.0), 0.0, 90.0, 0.0, 90.0, 16 / 9)
    assert np.allclose(np.sort(corners[:, 0]), [70, 70, 130, 130])
    assert np.allclose(np.sort(corners[:, 1]), [200 - 16.875] * 2 + [200 + 16.875] * 2)
    # At the horizon, facing east: the view is cut at the footprint's range, all of it ahead.
    level = footprint((0.0, 0.0, 30.0), 90.0, 0.0, 0.0, 90.0, 16 / 9)
    reach = np.hypot(level[:, 0], level[:, 1])
    assert np.all(reach <= replay.FOOTPRINT_RANGE_M + 1e-6) and np.all(level[:, 0] > 0)


def _near(img: np.ndarray, xy, colour, radius: int = 2, tolerance: float = 40.0) -> bool:
    x, y = xy
    patch = img[max(0, y - radius):y + radius + 1, max(0, x - radius):x + radius + 1].astype(float)
    return bool((np.linalg.norm(patch - np.array(colour, float), axis=-1) < tolerance).any())


def test_the_gif_shows_the_map_and_the_track_flown_so_far(mission, tmp_path, capsys):
    folder, m = mission
    out = tmp_path / "replay.gif"
    assert main(["replay", str(folder), "-o", str(out), "--frames", "12", "--size", "240"]) == 0
    assert "12 frames" in capsys.readouterr().out
    view = Renderer(Mission.read(folder), size_px=240).view
    midway = view.px(*((m["p0"] + m["p1"]) / 2)[:2])
    with Image.open(out) as gif:
        assert gif.n_frames == 12
        first = np.asarray(gif.convert("RGB"))
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"))
    assert first.shape == last.shape == (240, 240 + 200, 3)
    the_map = first[:, :240].astype(float)
    assert the_map.std() > 10                             # terrain and forest, not a blank canvas
    # Robot 0's track north of its start: drawn by the end, not at the first instant.
    assert _near(last, midway, ROBOT_COLOURS[0]) and not _near(first, midway, ROBOT_COLOURS[0])
    assert not np.array_equal(first, last)


def test_an_mp4_without_ffmpeg_says_to_write_a_gif(mission, tmp_path, monkeypatch, capsys):
    folder, _ = mission
    monkeypatch.setattr(replay.shutil, "which", lambda name: None)
    assert main(["replay", str(folder), "-o", str(tmp_path / "m.mp4")]) == 2
    err = capsys.readouterr().err
    assert "ffmpeg" in err and "m.gif" in err
    assert not (tmp_path / "m.mp4").exists()


def test_a_folder_without_records_is_refused(tmp_path, capsys):
    assert main(["replay", str(tmp_path), "-o", str(tmp_path / "m.gif")]) == 2
    assert "not a mission folder" in capsys.readouterr().err
