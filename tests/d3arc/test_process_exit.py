"""d3arc.process_exit: a role ends as the interpreter ends (threading's exit hooks, the join of its
threads, atexit, buffered output, its status) but without the module teardown."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import atexit, os, sys, threading
from d3arc.process_exit import exit_process

hooked = threading.Event()
threading._register_atexit(lambda: (print("threading hook"), hooked.set()))

def worker():
    hooked.wait(10)          # ends only once the hook has run: the join must come after it
    print("thread done")

threading.Thread(target=worker).start()
atexit.register(lambda: print("atexit"))

class Teardown:
    def __del__(self, write=os.write):   # print and sys may be gone by then: the raw fd is not
        write(1, b"module teardown\n")

KEEP = Teardown()            # a module global: only the interpreter's teardown deletes it
print("buffered, not flushed", end="")
print()
exit_process(STATUS)
"""


def _run(status: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # stdout is a pipe, so print() is block-buffered: only the flush at exit gets it out.
    return subprocess.run([sys.executable, "-c", SCRIPT.replace("STATUS", status)], capture_output=True,
                          text=True, env=env, timeout=60)


def test_the_exit_hooks_threads_and_streams_run_and_the_status_is_kept():
    done = _run("3")
    assert done.returncode == 3, done.stderr
    lines = done.stdout.splitlines()
    assert lines == ["buffered, not flushed", "threading hook", "thread done", "atexit"], done.stdout
    assert "module teardown" not in done.stdout


def test_none_is_success_and_words_are_an_error_on_stderr():
    assert _run("None").returncode == 0
    words = _run("'flight-sim: bad port'")
    assert words.returncode == 1
    assert "flight-sim: bad port" in words.stderr
