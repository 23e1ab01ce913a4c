"""The process supervisor behind ``d3arc run``: deaths are noticed and named, and nothing outlives it."""

import io
import json
import os
import sys
import time

from launcher.supervisor import JsonlFollower, Role, Supervisor, supervise


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A killed orphan stays a zombie until init reaps it, which a loaded machine may take a while to do.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_essential_death_is_reported_with_its_log(tmp_path):
    out = io.StringIO()
    with Supervisor(tmp_path, out=out) as sup:
        sup.start(Role("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"]))
        sup.start(Role("crasher", [sys.executable, "-c", "print('boom: bad wiring'); raise SystemExit(3)"]))
        why = supervise(sup, done=lambda: False, on_tick=lambda: None, poll_s=0.05)
        sleeper = sup.roles[0].process.pid
    assert why == "died"
    assert "crasher stopped (exit status 3)" in out.getvalue() and "boom: bad wiring" in out.getvalue()
    time.sleep(0.2)
    assert not _alive(sleeper)


def test_non_essential_death_does_not_stop_the_mission(tmp_path):
    out = io.StringIO()
    with Supervisor(tmp_path, out=out) as sup:
        sup.start(Role("agent-1", [sys.executable, "-c", "raise SystemExit(1)"], essential=False))
        ticks = []
        why = supervise(sup, done=lambda: len(ticks) > 20, on_tick=lambda: ticks.append(1), poll_s=0.02)
    assert why == "done" and "agent-1 stopped (exit status 1)" in out.getvalue()


def test_children_of_a_role_are_stopped_too(tmp_path):
    pidfile = tmp_path / "child.pid"
    code = ("import subprocess, sys, time;"
            "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']);"
            f"open({str(pidfile)!r}, 'w').write(str(p.pid)); time.sleep(60)")
    with Supervisor(tmp_path) as sup:
        sup.start(Role("parent", [sys.executable, "-c", code]))
        deadline = time.time() + 10
        while not pidfile.exists() or not pidfile.read_text():
            assert time.time() < deadline
            time.sleep(0.05)
    child = int(pidfile.read_text())
    time.sleep(0.2)
    assert not _alive(child)


def test_jsonl_follower_reads_only_whole_new_lines(tmp_path):
    path = tmp_path / "m.jsonl"
    follower = JsonlFollower(path)
    assert follower.read() == []
    with open(path, "w") as f:
        f.write(json.dumps({"a": 1}) + "\n" + '{"b": ')
    assert follower.read() == [{"a": 1}]
    with open(path, "a") as f:
        f.write("2}\n")
    assert follower.read() == [{"b": 2}]


def test_the_summary_says_why_each_lost_robot_was_lost(tmp_path):
    import signal

    from launcher.mission import say_why_robots_were_lost

    crash = ("import sys; print('2026-12-15 06:11:14,713 uav/0 ERROR uav_agent: robot 0 is out of the mission: "
             "the vehicle disarmed in flight, 1.1 m from its goal (autopilot said: Crash detected: collision with "
             "an obstacle)', flush=True); sys.exit(4)")
    with Supervisor(tmp_path, out=io.StringIO()) as sup:
        agents = [sup.start(Role("uav-agent-0", [sys.executable, "-c", crash], essential=False)),
                  sup.start(Role("uav-agent-1", [sys.executable, "-c", "import time; time.sleep(60)"],
                                 essential=False)),
                  sup.start(Role("uav-agent-2", [sys.executable, "-c", "pass"], essential=False))]
        os.killpg(agents[1].process.pid, signal.SIGKILL)
        for a in agents:
            a.process.wait(10)
    said = "crashed (the vehicle disarmed in flight): what the robot told the RC (RobotOut)"
    summary = {"robots": {"0": {"lost": True}, "1": {"lost": True}, "2": {"lost": False}}}
    assert say_why_robots_were_lost(summary, agents)
    # What the robot itself told the RC stands: the exit status adds nothing to it.
    told = {"robots": {"0": {"lost": True, "lost_because": said}}}
    assert not say_why_robots_were_lost(told, agents) and told["robots"]["0"]["lost_because"] == said
    robots = summary["robots"]
    assert robots["0"]["lost_because"] == ("crashed (the vehicle disarmed in flight): the vehicle disarmed in "
                                           "flight, 1.1 m from its goal (autopilot said: Crash detected: "
                                           "collision with an obstacle)")
    assert robots["1"]["lost_because"] == "killed by signal SIGKILL"
    assert "lost_because" not in robots["2"]
