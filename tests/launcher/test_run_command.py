"""``d3arc run``'s parts that need no processes: ports, the role command lines, the progress lines."""

from __future__ import annotations

import io
import random
import socket

from launcher.console import Progress
from launcher.ports import pick_ports
from launcher.roles import MALLOC_TUNING, role_commands, role_environment
from d3arc.config import load


def test_ports_are_free_and_apart():
    p = pick_ports(3, random.Random(5))
    assert p["listen"] == p["base"] + 3
    for port in range(p["base"], p["base"] + 6):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
    with socket.socket() as s:
        s.bind(("127.0.0.1", p["zenoh"]))


def test_every_role_gets_the_scenario_and_the_ports(tmp_path):
    cfg = load(None, ["mission.robots=2"])
    ports = {"zenoh": 7001, "base": 21000, "listen": 21002}
    roles = role_commands(cfg, tmp_path / "scenario.toml", tmp_path, ports, models="models", flavour="px4",
                          rc_position=(1.0, 2.0, 3.0), spawn="10,10;20,20")
    names = [r.name for r in roles]
    assert names == ["flight-sim", "rc-station", "uav-agent-0", "uav-agent-1"]
    assert [r.essential for r in roles] == [True, True, False, False]
    for r in roles:
        assert str(tmp_path / "scenario.toml") in r.argv and "7001" in r.argv
    sim = roles[0].argv
    assert sim[sim.index("--vehicles") + 1] == "2" and sim[sim.index("--gcs-port") + 1] == "0"
    assert sim[sim.index("--spawn") + 1] == "10,10;20,20"
    agent1 = roles[3].argv
    assert "udpin://127.0.0.1:21001" in agent1 and agent1[agent1.index("--sysid") + 1] == "2"
    assert "--rc-position=1.000,2.000,3.000" in agent1


def test_progress_prints_timesteps_and_events():
    out = io.StringIO()
    p = Progress(2, out)
    for rec in ({"type": "mission_start", "t": 0.0, "mission": "m", "robots": 2, "strategy": "ch-rbs", "seed": 1,
                 "time_limit_s": 60, "limited": [1]},
                {"type": "command", "t": 15.0, "robot": 0, "kind": "move"},
                {"type": "report", "t": 20.0, "robot": 1, "task_k": 1, "decision": "offload", "scs": 0.4,
                 "in_cfa": True},
                {"type": "remote_detection", "t": 20.0, "robot": 1, "task_k": 1, "frames": 33, "scs": 0.4},
                {"type": "cfa", "t": 21.0, "sender": 1, "position": [1, 2, 3], "confidence": 0.55, "relayed_to": [0]},
                {"type": "timestep", "k": 1, "t_end": 22.0, "duration_s": 7.0, "eta_k": 0.4},
                {"type": "robot_lost", "t": 30.0, "robot": 0},
                {"type": "mission_end", "t": 40.0, "reason": "time_limit", "success": False, "k": 3}):
        p.feed(rec)
    lines = out.getvalue().splitlines()
    assert "limited-detection [1]" in lines[0]
    assert any("k=1" in ln and "r0:- 0.00>move" in ln and "r1:offload+cfa 0.40>ready" in ln for ln in lines)
    assert any("offload: robot 1" in ln for ln in lines)
    assert any("CFA: robot 1 calls for aid at (1, 2, 3)" in ln and "relayed to [0]" in ln for ln in lines)
    assert any("robot 0 lost" in ln for ln in lines)
    assert p.ended and p.offloads == 1


def test_the_roles_get_one_cnn_thread_and_the_malloc_tuning_unless_the_caller_says_otherwise():
    env = role_environment({})
    assert env["OMP_NUM_THREADS"] == env["MKL_NUM_THREADS"] == "1"
    assert all(env[k] == v for k, v in MALLOC_TUNING.items())
    assert int(env["MALLOC_MMAP_THRESHOLD_"]) > 15 << 20   # a window's largest activation stays in the heap
    mine = role_environment({"MALLOC_TRIM_THRESHOLD_": "0", "OMP_NUM_THREADS": "2"})
    assert mine["MALLOC_TRIM_THRESHOLD_"] == "0" and mine["OMP_NUM_THREADS"] == "2"
