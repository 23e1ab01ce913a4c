"""A persistent mission stack: one process that runs mission after mission, each exactly as ``d3arc run``
runs it, keeping what is costly to start between them.

What it keeps is a role launcher (``launcher.prefork``) that has imported everything every role of a
mission imports (torch, the detectors, cv2, pymavlink, JSBSim, Zenoh, MAVSDK, flight-sim, the agent and
the RC), loaded the CNNs and numba's kernels and built the default world's terrain and forest
(``warm_up``). Each mission's flight-sim, RC and agents are forked from it, so no mission pays for an
interpreter's start-up or an import again; each still builds its own world, opens its own Zenoh router
on fresh ports and connects its own MAVLink. A mission on a stack is therefore the same processes with
the same inputs as under ``d3arc run``: it writes the same mission.jsonl, byte for byte, and nothing
of one mission (a crashed role, a stuck socket, a robot's state) can reach the next, which a stack
that reset long-lived roles in place could not promise.

    stack = Stack()                                     # python -m launcher.stack, started once
    status = stack.run(scenario_path, out_dir, flavour="px4", wall_limit_s=900)
    stack.close()

Protocol (JSON lines): to the stack on stdin ``{"scenario", "out", "flavour", "wall_limit_s", "models",
"verbose"}``; from it on stdout ``{"ready": true, "pid"}`` once its launcher is up, then per mission
``{"status": N, "mission": K, "wall_s"}`` (``d3arc run``'s exit status; K counts the stack's missions). The
mission's console (what ``d3arc run`` prints) goes to ``out/run.log``. A closed stdin or SIGINT ends it:
SIGINT during a mission stops that mission as Ctrl-C stops ``d3arc run`` (status 130), then the stack.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from launcher.prefork import PRELOAD

# Everything the roles import at start-up that takes time (measured with python -X importtime): imported
# once by the stack's launcher. None of them starts a thread on import (a fork copies only the caller's),
# which tests/launcher/test_stack.py checks.
STACK_PRELOAD = (*PRELOAD, "jsbsim", "zenoh", "mavsdk", "flight_sim.app", "flight_sim.mission_host",
                 "uav_agent.cli", "uav_agent.agent", "rc_station.cli", "rc_station.station")


def warm_up() -> None:
    """What the stack's launcher does after its imports, for every role it forks to inherit: the CNNs
    loaded (``detectors.preload``), numba's kernels loaded, and the default scenario's terrain and
    forest built (flight-sim, the RC and the agents each build the world; its static part is cached
    per world seed)."""
    import cv2

    import detectors
    from d3arc.config import load
    from flight_sim.world import World

    from flight_sim.sim import load_kernels

    detectors.preload()
    load_kernels()         # numba's compiled ray and control loops, loaded from its cache
    # OpenCV's thread pool does not survive a fork: the world is built on this thread alone, so that
    # no pool exists yet and each role starts its own on first use (the result is the same).
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        World.from_config(load(None, []))
    finally:
        cv2.setNumThreads(threads)


# Wall seconds the stack gets to come up (its launcher's imports) and, after a mission, to answer.
READY_WALL_S = 120.0


# ------------------------------------------------------------------------------------------ the stack
def stack_launcher(extra_env: dict[str, str] | None = None):
    """The stack's warm role launcher, with the environment its roles get (``MissionRun(env=extra_env)``'s):
    fixed for the launcher's life, as its preloaded modules read it."""
    from launcher.prefork import Launcher
    from launcher.roles import role_environment
    from launcher.supervisor import supervised_environment

    return Launcher(sys.executable, supervised_environment(role_environment(extra_env or {})),
                    preload=STACK_PRELOAD, warm=True)


def _serve() -> int:
    from d3arc.config import ConfigError, load
    from launcher.mission import MissionRun

    launcher = stack_launcher()
    out = sys.stdout
    sys.stdout = sys.stderr           # nothing but the protocol on the protocol's pipe
    _say(out, {"ready": True, "pid": os.getpid()})
    missions = 0
    try:
        for line in sys.stdin:
            if not line.strip():
                continue
            request = json.loads(line)
            if not launcher.alive:
                launcher = stack_launcher()
            missions += 1
            folder = Path(request["out"])
            folder.mkdir(parents=True, exist_ok=True)
            t0 = time.monotonic()
            with open(folder / "run.log", "w", buffering=1, encoding="utf-8") as console:
                try:
                    config = load(request["scenario"], [])
                    kwargs = {"models": request["models"]} if request.get("models") else {}
                    status = MissionRun(config, folder, flavour=request.get("flavour", "px4"),
                                        wall_limit_s=request.get("wall_limit_s"), stdout=console, stderr=console,
                                        verbose=bool(request.get("verbose")), launcher=launcher, **kwargs).run()
                except KeyboardInterrupt:
                    status = 130
                except ConfigError as exc:       # as d3arc run says it
                    print(f"d3arc: bad scenario: {exc}", file=console)
                    status = 2
                except Exception as exc:  # a bad scenario, a launcher that could not fork: this mission fails
                    import traceback
                    traceback.print_exc(file=console)
                    print(f"[d3arc] the stack could not run the mission: {exc}", file=console)
                    status = 1
            _say(out, {"status": status, "mission": missions, "wall_s": time.monotonic() - t0})
            if status == 130:
                break
    except KeyboardInterrupt:
        pass
    finally:
        # The end is under way (a closed stdin, the parent's death signal): a second signal must not
        # cut the launcher's close short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        launcher.close()
    return 0


def _say(out, msg: dict) -> None:
    try:
        out.write(json.dumps(msg) + "\n")
        out.flush()
    except (BrokenPipeError, ValueError):
        # Whoever asked is gone (its worker was stopped): nobody to answer, and the stack ends.
        raise KeyboardInterrupt from None


# ------------------------------------------------------------------------------------------ its user
class StackGone(RuntimeError):
    """The stack process ended (or never came up); the message says how."""


class Stack:
    """A stack process of one's own. ``die_with``: run in the child before exec (``preexec_fn``), e.g.
    to make the stack die with its parent. The process is started, and later waited for, by one thread
    kept for its whole life: Linux ties a child's parent-death signal to the thread that forked it."""

    def __init__(self, python: str = sys.executable, env: dict[str, str] | None = None, die_with=None):
        self.python = python
        self.missions = 0
        self._started = threading.Event()
        self._error: BaseException | None = None
        self.proc: subprocess.Popen | None = None
        self._owner = threading.Thread(target=self._own, args=(env, die_with), name="mission-stack", daemon=True)
        self._owner.start()
        self._started.wait()
        if self._error is not None:
            raise StackGone(f"could not start the stack: {self._error}")
        hello = self._read(READY_WALL_S)
        if not hello.get("ready"):
            raise StackGone(f"the stack did not come up: {hello}")
        self.pid = int(hello["pid"])

    def _own(self, env, die_with) -> None:
        try:
            self.proc = subprocess.Popen([self.python, "-m", "launcher.stack"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, env=env, preexec_fn=die_with,
                                         start_new_session=True, text=True,
                                         cwd=Path(__file__).resolve().parents[1])
        except OSError as exc:
            self._error = exc
            self._started.set()
            return
        self._started.set()
        self.proc.wait()

    def _read(self, timeout_s: float | None) -> dict:
        # A line, or what the stack's end says; the deadline guards a stack that hangs before answering.
        assert self.proc is not None
        result: dict = {}
        done = threading.Event()

        def read() -> None:
            line = self.proc.stdout.readline()
            if line:
                try:
                    result.update(json.loads(line))
                except ValueError:
                    result["garbled"] = line
            done.set()

        threading.Thread(target=read, daemon=True).start()
        if not done.wait(timeout_s) or not result:
            code = self.proc.poll()
            raise StackGone("the stack ended (" + (f"status {code}" if code is not None else "no answer") + ")")
        return result

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def run(self, scenario: Path, out: Path, *, flavour: str = "px4", wall_limit_s: float | None = None,
            models: str | None = None, verbose: bool = False) -> dict:
        """Run one mission into ``out``; returns ``{"status", "mission", "wall_s"}``. StackGone if the
        stack died on the way (the mission's run.log says what it had printed)."""
        request = {"scenario": str(scenario), "out": str(out), "flavour": flavour, "wall_limit_s": wall_limit_s,
                   "models": models, "verbose": verbose}
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        except (OSError, ValueError) as exc:
            raise StackGone(f"the stack is gone: {exc}") from None
        # The mission's own wall limit ends it; this only guards a stack that stopped answering.
        reply = self._read(None if wall_limit_s is None else wall_limit_s + READY_WALL_S)
        self.missions = int(reply.get("mission", self.missions + 1))
        return reply

    def close(self, timeout_s: float = 30.0) -> None:
        """End the stack after its mission (if any): stdin closed, then SIGINT, then SIGKILL."""
        if self.proc is None:
            return
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        for sig in (None, signal.SIGINT, signal.SIGKILL):
            if sig is not None:
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
            try:
                self.proc.wait(timeout=timeout_s if sig is None else 10.0)
                break
            except subprocess.TimeoutExpired:
                continue
        self._owner.join(timeout=5)


if __name__ == "__main__":
    from d3arc.process_exit import exit_process
    exit_process(_serve())
