"""Missions through ``d3arc run`` (see conftest.py for the scenario hooks)."""

from __future__ import annotations

import math
import os
import signal
import threading
import time

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]


def _ok(result) -> None:
    assert result.returncode == 0, result.stdout[-4000:]


def test_two_robot_mission_offloads_and_detects_onboard(cfa_mission, e2e):
    out, result = cfa_mission
    _ok(result)
    s = e2e.summary(out)
    assert s["end_reason"] in ("time_limit", "success"), s
    decisions = [r["decision"] for r in e2e.records(out) if r["type"] == "report" and r["task_k"] > 0]
    assert "offload" in decisions, decisions
    assert {"full", "quantized"} & set(decisions), decisions
    remote = [r for r in e2e.records(out) if r["type"] == "remote_detection"]
    # A window is s = 3 s of 11 fps frames, or s / fv_CFA (1.5 s) when a robot answering a call offloads.
    assert remote and all(r["frames"] in (33, 16) for r in remote) and any(r["frames"] == 33 for r in remote)
    # The window crossed the shaped radio: it was charged a transmission time.
    assert s["transmission_time_s"] > 0 and s["computation_time_s"] > 0
    assert sorted(p.name for p in out.glob("vehicle*.tlog")) == ["vehicle1.tlog", "vehicle2.tlog"]
    assert (out / "scenario.toml").is_file()
    # The live progress: one line per timestep and the events.
    assert "k=1 " in result.stdout and "offload: robot" in result.stdout and "summary:" in result.stdout


def test_cfa_is_called_and_another_robot_joins(cfa_mission, e2e):
    out, result = cfa_mission
    _ok(result)
    recs = e2e.records(out)
    calls = [r for r in recs if r["type"] == "cfa"]
    assert calls, "no call for aid"
    joined = [r for r in recs if r["type"] == "report" and r["in_cfa"]
              and any(r["robot"] != c["sender"] and r["t"] > c["t"] for c in calls)]
    assert joined, "no second robot answered a call for aid"
    assert "CFA: robot" in result.stdout


def test_same_scenario_and_seed_give_an_identical_mission_log(cfa_mission, tmp_path, stub_env, e2e):
    out, first = cfa_mission
    _ok(first)
    again = e2e.d3arc_run(tmp_path, e2e.CFA_SCENARIO, stub_env)
    _ok(again)
    a, b = (out / "mission.jsonl").read_bytes(), (tmp_path / "mission.jsonl").read_bytes()
    if a != b:
        la, lb = a.decode().splitlines(), b.decode().splitlines()
        i = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y), min(len(la), len(lb)))

        def line(lines):
            return lines[i][:400] if i < len(lines) else "<end>"

        pytest.fail(f"mission.jsonl differs from line {i + 1}:\n  {line(la)}\n  {line(lb)}")


def test_a_killed_agent_is_reported_and_the_mission_completes_with_the_rest(tmp_path, stub_env, e2e):
    """Two robots are lost mid-mission: robot 1's agent is killed (SIGKILL: it cannot say a word), and a
    ground station terminates robot 2's flight over MAVLink (its agent sees the vehicle disarm in
    flight and tells the RC why). The mission completes with robot 0, and the summary says why each
    was lost: robot 1 from how its process ended, robot 2 in its own words, as the RC heard them."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from launcher.mission import MissionRun
    from d3arc.config import load
    from launcher.supervisor import JsonlFollower

    config = load(None, [f"mission.time_limit_s={e2e.MISSION_S:g}", "mission.robots=3"])
    out = tmp_path / "run"
    killed, terminated = {}, {}
    import io
    buf_out, buf_err = io.StringIO(), io.StringIO()
    run = MissionRun(config, out, wall_limit_s=150, env=stub_env, stdout=buf_out, stderr=buf_err)

    def killer():
        follow = JsonlFollower(out / "mission.jsonl")
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (killed and terminated):
            for r in follow.read():
                # A robot that has done a task is mid-mission.
                if r["type"] == "report" and r["robot"] == 1 and r["task_k"] >= 1 and not killed:
                    agent = next(x for x in run.roles if x.name == "uav-agent-1")
                    os.killpg(agent.process.pid, signal.SIGKILL)
                    killed["t"] = r["t"]
                if r["type"] == "report" and r["robot"] == 2 and r["task_k"] >= 1 and not terminated:
                    # Flight termination to vehicle 3 (robot 2) on its MAVLink port.
                    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{run.ports['listen'] + 2}",
                                                     source_system=255, source_component=190)
                    gcs.mav.command_long_send(3, 1, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1, 0, 0, 0, 0, 0, 0)
                    gcs.close()
                    terminated["t"] = r["t"]
            time.sleep(0.1)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    status = run.run()
    t.join(5)
    log = buf_out.getvalue() + buf_err.getvalue()
    assert killed and terminated, "robots 1 and 2 never finished a task:\n" + log[-3000:]
    assert status == 0, log[-3000:]
    assert "uav-agent-1 stopped (killed by signal SIGKILL)" in log
    recs = e2e.records(out)
    lost = {r["robot"]: r for r in recs if r["type"] == "robot_lost"}
    assert sorted(lost) == [1, 2], lost
    # Robot 2 said why, over the radio, before its token went; robot 1 could not.
    assert "Flight termination" in lost[2].get("reason", ""), lost[2]
    assert "reason" not in lost[1], lost[1]
    # Robot 0 went on working after the others were lost, and the mission ended normally.
    later = [r for r in recs if r["type"] == "report" and r["robot"] == 0 and r["t"] > max(x["t"] for x in lost.values())]
    assert later, "robot 0 did nothing after robots 1 and 2 were lost"
    s = e2e.summary(out)
    assert s["end_reason"] in ("time_limit", "success") and s["robots"]["1"]["lost"] and s["robots"]["2"]["lost"]
    # Why each was lost, in the file and in the printed summary.
    assert s["robots"]["1"]["lost_because"] == "killed by signal SIGKILL"
    assert "robot 1 (lost: killed by signal SIGKILL)" in log
    why = s["robots"]["2"]["lost_because"]
    assert why.startswith("crashed (the vehicle disarmed in flight): the vehicle disarmed in flight") and \
        "Flight termination active" in why, why
    # What robot 2's onboard CNNs cost is logged on its way out too (the mission benchmark adds it up).
    assert "onboard CNN: " in (out / "logs" / "uav-agent-2.log").read_text(errors="replace")


def _spawn_beside_a_tree(config):
    """A spawn point about 1.2 m outside the crown of a tree near the base station, at the height the
    mission flies (just above the crown base, where the crown is widest), with nothing else near."""
    import numpy as np

    from flight_sim.world import World

    w = World.from_config(config)
    f = w.forest
    bx, by, _ = w.base_station
    order = np.argsort(np.hypot(f.x - bx, f.y - by))
    for i in order[:200]:
        if not (3.0 <= f.crown_base[i] <= 6.0 and f.height[i] >= 14.0):
            continue
        alt = float(f.crown_base[i]) + 1.0
        r = float(f.crown_radius[i]) * (f.height[i] - alt) / (f.height[i] - f.crown_base[i])
        for ang in np.radians(np.arange(0, 360, 30)):
            d = r + 1.2
            x, y = float(f.x[i] + d * math.cos(ang)), float(f.y[i] + d * math.sin(ang))
            others = np.hypot(f.x - x, f.y - y) - f.crown_radius
            others[i] = np.inf
            if others.min() > 6.0:
                return (x, y), alt, int(i)
    pytest.skip("no tree near the base station suits the obstacle scenario")


def test_a_tree_in_the_way_suppresses_a_move(tmp_path, stub_env, e2e):
    from d3arc.config import load

    base = ["mission.robots=1", "mission.time_limit_s=45", "d3arc.axis_range_m=4"]
    (x, y), alt, tree = _spawn_beside_a_tree(load(None, base))
    result = e2e.d3arc_run(tmp_path, [*base, f"mission.altitude_m={alt:.2f}"], stub_env, "--spawn", f"{x:.3f},{y:.3f}")
    _ok(result)
    agent_log = (tmp_path / "logs" / "uav-agent-0.log").read_text()
    assert "suppressed" in agent_log, f"no move toward tree {tree} was suppressed:\n{agent_log[-3000:]}"
    assert e2e.summary(tmp_path)["robots"]["0"]["tasks"] >= 1
    sim_log = (tmp_path / "logs" / "flight-sim.log").read_text().lower()
    assert "crash" not in sim_log, sim_log[-2000:]


def test_ctrl_c_ends_the_mission_with_a_summary_and_no_process_left(tmp_path, stub_env, e2e):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "launcher.cli", "run", "--out", str(tmp_path), "--wall-limit", "120",
           "--set", "mission.time_limit_s=120"]
    proc = subprocess.Popen(cmd, cwd=e2e.ROOT, env={**os.environ, **stub_env}, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            path = tmp_path / "mission.jsonl"
            if path.is_file() and '"type":"timestep"' in path.read_text():
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stdout[-3000:]
    assert "interrupted" in stdout and e2e.summary(tmp_path)["end_reason"] == "stopped"
    time.sleep(0.5)
    left = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if str(tmp_path).encode() in f.read():
                    left.append(pid)
        except OSError:
            pass
    assert not left, f"processes of the mission still running: {left}"


# Two clearings 16-18 m south of fire site 0 (2.3 and 2.5 m from the nearest crown), 6 m apart: the
# robots take off with the fire 10-30 degrees right of their nose. From the base station's clearing the
# fire lay behind them, and whether a 60 s random walk ever turned a camera to it was down to chance.
SPAWN_FACING_FIRE_0 = "275.1,203.0;279.9,199.1"


def test_default_mission_with_the_shipped_cnns_sees_the_fire(tmp_path, e2e):
    """The real path of the CNNs: the committed Full and Quantized weights (no stub), fire site 0, the
    robots taking off 16-18 m from it and facing it. The CNNs' confidences are what decide the mission.
    ch-rbs, whose first moves keep the fire in view; d3arc with the shipped networks runs end to end
    in tests/e2e/test_campaign.py."""
    overrides = ["mission.fire_site=0", "mission.base_station_site=0", f"mission.time_limit_s={e2e.MISSION_S:g}"]
    result = e2e.d3arc_run(tmp_path, overrides, {}, "--spawn", SPAWN_FACING_FIRE_0)
    _ok(result)
    s = e2e.summary(tmp_path)
    assert s["end_reason"] in ("time_limit", "success"), s
    reports = [r for r in e2e.records(tmp_path) if r["type"] == "report" and r["task_k"] > 0]
    # A window with the fire in view (the camera's ground truth) is seen clearly by the real CNNs, and
    # none without it raises an alarm (the mission may end at the first clear sighting).
    seen = [r["scs"] for r in reports if (r.get("fire_share_max") or 0.0) > 0.001]
    unseen = [r["scs"] for r in reports if not (r.get("fire_share_max") or 0.0)]
    assert seen and max(seen) >= 0.5, ([r["scs"] for r in reports], seen)
    assert all(v < 0.5 for v in unseen), unseen
    if s["success"]:
        assert s["false_positive"] is not True
