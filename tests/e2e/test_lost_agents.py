"""A mission whose every agent dies before the mission clock starts ends at once (exit 1, the RC's
summary written) instead of waiting for a first timestep that can never come."""

from __future__ import annotations

import io
import os
import signal
import threading
import time

import pytest

pytestmark = pytest.mark.e2e


def test_a_mission_without_any_agent_left_ends(tmp_path, stub_env):
    from d3arc.config import load
    from launcher.mission import MissionRun

    config = load(None, ["mission.time_limit_s=60", "mission.robots=2"])
    out = tmp_path / "run"
    buf_out, buf_err = io.StringIO(), io.StringIO()
    run = MissionRun(config, out, wall_limit_s=150, env=stub_env, stdout=buf_out, stderr=buf_err)
    killed = []

    def kill_the_agents():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(killed) < 2:
            for role in list(run.roles):
                if role.name.startswith("uav-agent-") and role.process is not None and role.name not in killed:
                    try:
                        # The process itself: a forked role may not lead its own group yet.
                        os.kill(role.process.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        continue
                    killed.append(role.name)
            time.sleep(0.05)

    t = threading.Thread(target=kill_the_agents, daemon=True)
    t.start()
    t0 = time.monotonic()
    status = run.run()
    t.join(5)
    log = buf_out.getvalue() + buf_err.getvalue()
    assert sorted(killed) == ["uav-agent-0", "uav-agent-1"], log[-3000:]
    assert status == 1, log[-3000:]
    assert "every robot's agent is gone: ending the mission" in log
    assert time.monotonic() - t0 < 100, log[-3000:]
