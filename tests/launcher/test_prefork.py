"""The role launcher (launcher.prefork): a role forked from it is the role typed in a terminal (its own
session, log, environment, argv, exit status or signal) and computes bit-identical CNN confidences."""

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from launcher.supervisor import Role, Supervisor
from launcher.prefork import Launcher

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


@pytest.fixture
def launcher():
    it = Launcher(sys.executable, ENV)
    yield it
    it.close()


def test_a_forked_role_computes_what_a_fresh_interpreter_does(tmp_path, launcher):
    fresh, forked = tmp_path / "fresh.json", tmp_path / "forked.json"
    env = {**ENV, "CNN_PROBE_MARK": "given to the role"}
    subprocess.run([sys.executable, "-m", "tests.launcher.cnn_probe", str(fresh)], env=env, check=True,
                   cwd=ROOT, timeout=120)
    proc = launcher.spawn(["tests.launcher.cnn_probe", str(forked)], env, tmp_path / "probe.log", cwd=str(ROOT))
    assert proc.wait(timeout=120) == 0, (tmp_path / "probe.log").read_text()
    a, b = json.loads(fresh.read_text()), json.loads(forked.read_text())
    assert b["session_leader"] and b["env"] == "given to the role" and b["argv"] == [str(forked)]
    assert a["threads"] == b["threads"] == 1
    assert a["full"] == b["full"] and a["quantized"] == b["quantized"]
    assert "probe done" in (tmp_path / "probe.log").read_text()


def test_exit_statuses_signals_and_tracebacks_come_back(tmp_path, launcher):
    def start(code, name):
        return launcher.spawn(["tests.launcher.exit_probe", code], ENV, tmp_path / f"{name}.log", cwd=str(ROOT))

    assert start("exit:3", "three").wait(timeout=30) == 3
    assert start("raise", "raise").wait(timeout=30) == 1
    assert "ValueError: probe failed on purpose" in (tmp_path / "raise.log").read_text()
    assert start("message", "message").wait(timeout=30) == 1
    assert "a role's own error message" in (tmp_path / "message.log").read_text()
    sleeper = start("sleep", "sleep")
    time.sleep(0.3)
    assert sleeper.poll() is None
    with open(f"/proc/{sleeper.pid}/cmdline", "rb") as f:     # what ps and pgrep -f show
        assert f.read().rstrip(b"\0") == f"{sys.executable} -m tests.launcher.exit_probe sleep".encode()
    os.killpg(sleeper.pid, signal.SIGKILL)       # its own process group, as a Popen role's
    assert sleeper.wait(timeout=30) == -signal.SIGKILL
    interrupted = start("sleep", "interrupted")
    time.sleep(0.3)
    os.killpg(interrupted.pid, signal.SIGINT)    # a KeyboardInterrupt, as in any interpreter
    assert interrupted.wait(timeout=30) == -signal.SIGINT
    assert "KeyboardInterrupt" in (tmp_path / "interrupted.log").read_text()


def test_a_role_ends_as_an_interpreter_does(tmp_path, launcher):
    """Its non-daemon threads are joined and its atexit hooks run (Zenoh sessions close there)."""
    proc = launcher.spawn(["tests.launcher.exit_probe", "finalize"], ENV, tmp_path / "f.log", cwd=str(ROOT))
    assert proc.wait(timeout=30) == 0
    assert (tmp_path / "f.log").read_text().splitlines()[-2:] == ["thread finished", "atexit ran"]


def test_an_unknown_module_fails_as_python_m_would(tmp_path, launcher):
    proc = launcher.spawn(["no_such_module_anywhere"], ENV, tmp_path / "x.log")
    assert proc.wait(timeout=30) == 1
    assert "No module named no_such_module_anywhere" in (tmp_path / "x.log").read_text()


def test_the_supervisor_forks_preloaded_roles_and_stops_them(tmp_path):
    out = io.StringIO()
    with Supervisor(tmp_path, out=out, env={"PYTHONPATH": str(ROOT)}, preload_python=sys.executable) as sup:
        forked = sup.start(Role("forked", [sys.executable, "-m", "tests.launcher.exit_probe", "sleep"],
                                preloaded=True))
        plain = sup.start(Role("plain", [sys.executable, "-m", "tests.launcher.exit_probe", "sleep"]))
        assert isinstance(plain.process, subprocess.Popen)
        assert not isinstance(forked.process, subprocess.Popen)
        time.sleep(0.3)
        assert forked.process.poll() is None
    assert forked.process.poll() is not None and plain.process.poll() is not None
    assert sup.launcher._proc.poll() is not None


def test_a_launcher_that_cannot_preload_leaves_the_roles_to_fresh_interpreters(tmp_path):
    broken = tmp_path / "site"
    broken.mkdir()
    (broken / "torch.py").write_text("raise ImportError('this torch is broken on purpose')\n")
    out = io.StringIO()
    env = {"PYTHONPATH": os.pathsep.join((str(broken), str(ROOT)))}
    with Supervisor(tmp_path / "logs", out=out, env=env, preload_python=sys.executable) as sup:
        role = sup.start(Role("probe", [sys.executable, "-m", "tests.launcher.exit_probe", "exit:4"],
                              preloaded=True))
        assert role.process.wait(timeout=30) == 4
    assert isinstance(role.process, subprocess.Popen) and sup.launcher is None
    assert "the role launcher did not come up" in out.getvalue()
