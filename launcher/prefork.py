"""Roles forked from one process that imported torch once: how ``d3arc run`` starts the RC and the agents.

Each role stays what it is when typed in a terminal: its own OS process in its own session, its own
log, ``python -m <module> <args>`` run as ``__main__`` with the environment it is given, its exit
status or signal. Only its parent differs: a *launcher* (``python -m launcher.prefork``) that imported
the modules every role of a mission needs and that take long to import (torch and the detectors;
the launcher spends 2.3-3.2 s of CPU on them here, which each of a 3-robot mission's four forked
roles would otherwise spend again while the two cores also build flight-sim's world), then forks one
child per role asked for. The children share those imports' memory until they write to it. A role ends as an interpreter does: Ctrl-C (SIGINT) is a
KeyboardInterrupt, and at its end the non-daemon threads are joined and the exit hooks run (Zenoh
sessions close there). The launcher runs with the environment its roles get, so what the preloaded
modules read from it at import (sitecustomize, OMP_NUM_THREADS for torch) is what a fresh role reads.

Safe to fork: the launcher runs one thread and imports nothing that starts threads (not Zenoh, not
MAVSDK: the roles import those themselves); torch has run no operation, so it has no thread pool yet.
The CNNs' confidences are bit-identical to a role started on its own (a test compares them).

Protocol, one JSON object per line. To the launcher, on its stdin: ``{"argv": [module, arg...],
"env": {...}, "log": path}``; a closed stdin ends it. From it, on its stdout: ``{"ready": true}`` once
imported, ``{"pid": N}`` per role started (``{"error": ...}`` if it could not fork), and
``{"exit": N, "returncode": R}`` when role N ends (R negative for a signal, as ``subprocess`` has it).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import setproctitle

from launcher.supervisor import die_with_parent

PRELOAD = ("numpy", "cv2", "torch", "detectors", "pymavlink.dialects.v20.common")
READY_WALL_S = 60.0


# ------------------------------------------------------------------------------------------ the launcher
def _serve(preload: tuple[str, ...] = PRELOAD, warm: bool = False) -> int:
    # Set once here, before any fork or change to the environment: it claims the room its children
    # need for their own titles.
    setproctitle.setproctitle(f"{sys.executable} -m launcher.prefork (role launcher)")
    for module in preload:
        __import__(module)
    if warm:
        from launcher.stack import warm_up
        warm_up()
    # The roles' Ctrl-C comes from d3arc run (they are in their own sessions); the launcher ends
    # when its stdin closes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = sys.stdout.fileno()
    _say(out, {"ready": True})
    children: set[int] = set()
    buffered = b""
    stdin = sys.stdin.fileno()
    open_in = True
    while open_in or children:
        readable, _, _ = select.select([stdin] if open_in else [], [], [], 0.05)
        if readable:
            chunk = os.read(stdin, 65536)
            if not chunk:
                open_in = False
            buffered += chunk
            while b"\n" in buffered:
                line, buffered = buffered.split(b"\n", 1)
                if line.strip():
                    _spawn(json.loads(line), out, stdin, children)
        _reap(out, children)
    return 0


def _say(fd: int, msg: dict) -> None:
    os.write(fd, (json.dumps(msg) + "\n").encode())


def _spawn(request: dict, out: int, stdin: int, children: set[int]) -> None:
    launcher_pid = os.getpid()
    try:
        pid = os.fork()
    except OSError as exc:
        _say(out, {"error": f"fork failed: {exc}"})
        return
    if pid == 0:
        code = 1
        try:
            code = _become_role(request, (out, stdin), launcher_pid)
        except KeyboardInterrupt:
            raise         # the interpreter ends on it as python -m does (killed by SIGINT)
        except BaseException:
            import traceback
            traceback.print_exc()
        # The role ends as under ``python -m``: SystemExit unwinds to the interpreter, which runs
        # threading's exit hooks (comms.session closes its Zenoh sessions there, flushing what was
        # put), joins the non-daemon threads, runs atexit and flushes its streams.
        raise SystemExit(code)
    children.add(pid)
    _say(out, {"pid": pid})


def _become_role(request: dict, launcher_fds: tuple[int, ...], launcher_pid: int) -> int:
    import runpy

    os.setsid()
    # A role stops as on Ctrl-C when its launcher ends (the launcher ends with whoever started it):
    # nothing of a mission outlives its supervisor, even one killed with SIGKILL.
    die_with_parent(signal.SIGINT)
    if os.getppid() != launcher_pid:          # it ended before the line above took effect
        return 130
    # What ps, top and pgrep -f show: the command a fresh interpreter of the role would have had.
    setproctitle.setproctitle(" ".join([sys.executable, "-m", *request["argv"]]))
    log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(log, 1)
    os.dup2(log, 2)
    for fd in (log, null, *launcher_fds):
        if fd > 2:
            os.close(fd)
    sys.stdin = open(0, "r", closefd=False)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    os.environ.clear()
    os.environ.update(request["env"])
    # An interpreter's own: Ctrl-C (and d3arc run's first stop signal) is a KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for sig in (signal.SIGTERM, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    if request.get("cwd"):
        os.chdir(request["cwd"])
    module, *args = request["argv"]
    sys.argv = [module, *args]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, (int, type(None))):
            print(exc.code, file=sys.stderr)
    except Exception:
        import traceback
        traceback.print_exc()
        code = 1
    return code


def _reap(out: int, children: set[int]) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            children.clear()
            return
        if pid == 0:
            return
        if pid in children:
            children.discard(pid)
            _say(out, {"exit": pid, "returncode": os.waitstatus_to_exitcode(status)})


def _launcher_lifeline() -> None:
    # The launcher ends (and with it every role it forked) when the thread that started it does.
    die_with_parent(signal.SIGTERM)


# ------------------------------------------------------------------------------------------ d3arc's side
class ForkedProcess:
    """A role forked by the launcher, with the part of ``subprocess.Popen`` the supervisor uses (it
    signals a role's process group, ``os.killpg(pid, ...)``, as for a Popen role)."""

    def __init__(self, launcher: "Launcher", pid: int):
        self._launcher, self.pid = launcher, pid

    @property
    def returncode(self) -> int | None:
        return self._launcher.returncode(self.pid)

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        code = self._launcher.wait(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
        return code


class Launcher:
    """The launcher process, started at once (its imports run while the caller does other work).
    ``preload``: the modules it imports before forking (default ``PRELOAD``)."""

    def __init__(self, python: str = sys.executable, env: dict[str, str] | None = None,
                 preload: tuple[str, ...] | None = None, warm: bool = False):
        self.python = python
        self.preload = tuple(preload or PRELOAD)
        argv = [python, "-m", "launcher.prefork", *(["--preload", ",".join(preload)] if preload else []),
                *(["--warm"] if warm else [])]
        self._proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, preexec_fn=_launcher_lifeline,
                                      env=env, start_new_session=True, cwd=Path(__file__).resolve().parents[1])
        self._lock = threading.Condition()
        self._ready = False
        self._pids: list[int] = []
        self._errors: list[str] = []
        self._exits: dict[int, int] = {}
        self._gone = False
        self._reader = threading.Thread(target=self._read, name="prefork-launcher", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self._proc.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            with self._lock:
                if msg.get("ready"):
                    self._ready = True
                elif "pid" in msg:
                    self._pids.append(int(msg["pid"]))
                elif "error" in msg:
                    self._errors.append(str(msg["error"]))
                elif "exit" in msg:
                    self._exits[int(msg["exit"])] = int(msg["returncode"])
                self._lock.notify_all()
        with self._lock:
            self._gone = True
            self._lock.notify_all()

    def spawn(self, argv: list[str], env: dict[str, str], log: Path, cwd: str | None = None) -> ForkedProcess:
        """Fork ``python -m argv[0] argv[1:]`` from the launcher; raises RuntimeError if it cannot."""
        request = {"argv": list(argv), "env": dict(env), "log": str(log), "cwd": cwd or os.getcwd()}
        with self._lock:
            if not self._lock.wait_for(lambda: self._ready or self._gone, READY_WALL_S) or not self._ready:
                raise RuntimeError("the role launcher did not come up (python -m launcher.prefork)")
            before, errors = len(self._pids), len(self._errors)
            self._proc.stdin.write((json.dumps(request) + "\n").encode())
            self._proc.stdin.flush()
            if not self._lock.wait_for(lambda: len(self._pids) > before or len(self._errors) > errors or self._gone,
                                       READY_WALL_S) or len(self._pids) == before:
                raise RuntimeError("the role launcher could not start " + " ".join(argv)
                                   + (f": {self._errors[-1]}" if len(self._errors) > errors else ""))
            return ForkedProcess(self, self._pids[-1])

    @property
    def alive(self) -> bool:
        """Whether the launcher is still there to fork roles."""
        with self._lock:
            return not self._gone and self._proc.poll() is None

    @property
    def pid(self) -> int:
        """The launcher's own process (and process group): where the preloading's CPU time is counted."""
        return self._proc.pid

    def returncode(self, pid: int) -> int | None:
        with self._lock:
            if pid in self._exits:
                return self._exits[pid]
            if self._gone:
                # The launcher went away before its child: nobody can wait for it any more.
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    self._exits[pid] = -signal.SIGKILL
                    return self._exits[pid]
            return None

    def wait(self, pid: int, timeout: float | None) -> int | None:
        """Role ``pid``'s return code once it has ended, None if it has not within ``timeout`` s. A role
        whose launcher went away is looked at every half second (nobody reports its end any more)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            while (code := self.returncode(pid)) is None:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._lock.wait(0.5 if left is None else min(left, 0.5))
            return code

    def close(self) -> None:
        """End the launcher once its roles have ended (their exit statuses are read until then)."""
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._reader.join(timeout=2)


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    argv = sys.argv[1:]
    modules = PRELOAD
    if argv[:1] == ["--preload"]:
        modules, argv = tuple(m for m in argv[1].split(",") if m), argv[2:]
    exit_process(_serve(modules, warm=argv[:1] == ["--warm"]))
