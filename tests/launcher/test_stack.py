"""The persistent mission stack (launcher.stack): its launcher's imports are safe to fork from, a role
forked from it computes what a fresh interpreter does, and the stack answers mission after mission,
a broken one included. A whole mission on a stack against ``d3arc run`` is tests/e2e/test_campaign.py's."""

import json
import os
import subprocess
import sys
from pathlib import Path

from launcher.prefork import PRELOAD, Launcher
from launcher.stack import STACK_PRELOAD, Stack

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}

THREADS_AFTER = """
import os, sys
for m in sys.argv[1].split(","):
    __import__(m)
if sys.argv[2] == "warm":
    from launcher.stack import warm_up
    warm_up()
print(len(os.listdir("/proc/self/task")))
"""


def _threads_after(modules, warm: bool = False) -> int:
    out = subprocess.run([sys.executable, "-c", THREADS_AFTER, ",".join(modules), "warm" if warm else "cold"],
                         env=ENV, cwd=ROOT, check=True, capture_output=True, text=True, timeout=120)
    return int(out.stdout.split()[-1])


def test_the_stacks_imports_and_warm_up_start_no_thread_a_fork_would_lose():
    # A fork copies only the calling thread: anything the extra imports or the CNN loading started
    # would be missing (or hold a lock for ever) in every role forked after them.
    assert _threads_after(STACK_PRELOAD, warm=True) == _threads_after(STACK_PRELOAD) == _threads_after(PRELOAD)


def test_a_role_forked_from_the_stacks_warm_launcher_computes_what_a_fresh_interpreter_does(tmp_path):
    # Its CNNs were loaded by the launcher (detectors.preload) and reach the role through the fork.
    fresh, forked = tmp_path / "fresh.json", tmp_path / "forked.json"
    subprocess.run([sys.executable, "-m", "tests.launcher.cnn_probe", str(fresh)], env=ENV, check=True,
                   cwd=ROOT, timeout=120)
    launcher = Launcher(sys.executable, ENV, preload=STACK_PRELOAD, warm=True)
    try:
        proc = launcher.spawn(["tests.launcher.cnn_probe", str(forked)], ENV, tmp_path / "probe.log", cwd=str(ROOT))
        assert proc.wait(timeout=120) == 0, (tmp_path / "probe.log").read_text()
    finally:
        launcher.close()
    a, b = json.loads(fresh.read_text()), json.loads(forked.read_text())
    assert a["full"] == b["full"] and a["quantized"] == b["quantized"]


def test_the_stack_survives_a_broken_mission_and_counts_its_missions(tmp_path):
    stack = Stack(sys.executable, env=ENV)
    try:
        for k in (1, 2):
            out = tmp_path / f"m{k}"
            reply = stack.run(tmp_path / "no-such-scenario.toml", out, wall_limit_s=60)
            assert reply["status"] == 2 and reply["mission"] == k, reply
            assert "no-such-scenario.toml" in (out / "run.log").read_text()
            assert stack.alive
    finally:
        stack.close()
    assert not stack.alive
