"""Starts the roles of one mission as separate OS processes and looks after them.

Each role runs in its own session (process group) so that a whole role, with anything it spawned,
is stopped at once. The supervisor owns no mission logic: the RC decides when the mission ends
(it exits 0 after writing ``summary.json``); the supervisor only notices deaths, relays progress
from ``mission.jsonl`` and stops the rest.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, TextIO

if TYPE_CHECKING:
    from launcher.prefork import ForkedProcess, Launcher


@dataclass
class Role:
    """One process of the mission. ``essential``: the mission cannot go on without it. ``preloaded``:
    it may be forked from the supervisor's launcher (``launcher.prefork``) when there is one; its argv is
    then ``[python, "-m", module, arg...]``."""

    name: str
    argv: list[str]
    essential: bool = True
    preloaded: bool = False
    process: "subprocess.Popen | ForkedProcess | None" = field(default=None, repr=False)
    log_path: Path | None = None
    reported_dead: bool = False


PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGINT) -> None:
    """Have the kernel send ``sig`` to this process when the thread that started it ends (Linux:
    prctl PR_SET_PDEATHSIG), so that nothing outlives its supervisor, even one killed with SIGKILL.
    Called in a child before it runs (``preexec_fn``) or first thing in a forked one."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig))
    except OSError:
        pass


def _tail(path: Path, lines: int = 8) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def read_tail(path: Path, size: int = 20000) -> str:
    """The last ``size`` bytes of a role's log as text ("" if it cannot be read)."""
    try:
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - size))
            return f.read().decode(errors="replace")
    except OSError:
        return ""


def exit_text(returncode: int) -> str:
    """``exit status N`` or ``killed by signal NAME``, for a process's return code."""
    if returncode >= 0:
        return f"exit status {returncode}"
    try:
        return f"killed by signal {signal.Signals(-returncode).name}"
    except ValueError:
        return f"killed by signal {-returncode}"


def supervised_environment(env: dict[str, str] | None) -> dict[str, str]:
    """The environment every role (and the launcher that forks them) gets: the caller's with ``env``."""
    return {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"}


class Supervisor:
    """Start roles, watch them, stop them all. Use as a context manager so nothing outlives it."""

    def __init__(self, log_dir: Path, *, out: TextIO = sys.stderr, env: dict[str, str] | None = None,
                 preload_python: str | None = None, launcher: "Launcher | None" = None):
        self.log_dir = log_dir
        self.out = out
        self.env = supervised_environment(env)
        self.roles: list[Role] = []
        # A launcher of the caller's (a persistent stack's, launcher/stack.py) outlives this mission.
        self.launcher: Launcher | None = launcher
        self._own_launcher = launcher is None
        if launcher is None and preload_python:
            from launcher import prefork
            # Started now so that its imports run while the caller starts the other roles.
            self.launcher = prefork.Launcher(preload_python, self.env)

    def start(self, role: Role) -> Role:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        role.log_path = self.log_dir / f"{role.name}.log"
        role.process = None
        if role.preloaded and self.launcher is not None and role.argv[:2] == [self.launcher.python, "-m"]:
            try:
                role.process = self.launcher.spawn(role.argv[2:], self.env, role.log_path)
            except RuntimeError as e:
                print(f"[d3arc] {e}; starting {role.name} and the rest as fresh interpreters", file=self.out)
                if self._own_launcher:
                    self.launcher.close()
                self.launcher = None
        if role.process is None:
            with open(role.log_path, "wb") as log:
                # A role whose supervisor is killed stops as on Ctrl-C instead of running on, orphaned.
                role.process = subprocess.Popen(role.argv, stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL, env=self.env, start_new_session=True,
                                                preexec_fn=die_with_parent)
        self.roles.append(role)
        return role

    def check(self) -> Role | None:
        """Report each role that has died since the last call; return an essential one that did."""
        fatal = None
        for role in self.roles:
            rc = role.process.poll()
            if rc is None or role.reported_dead:
                continue
            role.reported_dead = True
            why = exit_text(rc)
            print(f"[d3arc] {role.name} stopped ({why}); its log: {role.log_path}", file=self.out)
            if rc != 0:
                tail = _tail(role.log_path)
                if tail:
                    print("    " + tail.replace("\n", "\n    "), file=self.out)
            if role.essential:
                fatal = role
        return fatal

    def stop_all(self, grace_s: float = 5.0) -> None:
        """SIGINT each role's process group, then SIGTERM, then SIGKILL for what is still there."""
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 1.0)):
            alive = [r for r in self.roles if r.process.poll() is None]
            if not alive:
                return
            for role in alive:
                try:
                    os.killpg(role.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(r.process.poll() is None for r in alive):
                time.sleep(0.05)

    def __enter__(self) -> "Supervisor":
        return self

    def close(self) -> None:
        """Stop every role, then the launcher (which reports its roles' exits until they are gone)."""
        self.stop_all()
        if self.launcher is not None and self._own_launcher:
            self.launcher.close()

    def __exit__(self, *exc) -> None:
        self.close()


class JsonlFollower:
    """Reads the lines appended to a growing JSONL file since the last call."""

    def __init__(self, path: Path):
        self.path = path
        self.offset = 0
        self.partial = b""

    def read(self) -> list[dict]:
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                chunk = f.read()
        except OSError:
            return []
        self.offset += len(chunk)
        data = self.partial + chunk
        lines = data.split(b"\n")
        self.partial = lines.pop()
        records = []
        for line in lines:
            if line.strip():
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    continue  # the RC writes whole lines; a torn line is only possible mid-crash
        return records


def supervise(supervisor: Supervisor, *, done: Callable[[], bool], on_tick: Callable[[], None],
              poll_s: float = 0.2) -> str:
    """Wait until ``done()`` or an essential role dies or Ctrl-C; return why: done|died|interrupted."""
    try:
        while True:
            on_tick()
            if supervisor.check() is not None:
                return "died"
            if done():
                return "done"
            time.sleep(poll_s)
    except KeyboardInterrupt:
        print("[d3arc] interrupted: stopping every role", file=supervisor.out)
        return "interrupted"
