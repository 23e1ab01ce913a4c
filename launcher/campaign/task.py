"""One campaign mission, on whichever Dask worker runs it: on the worker's persistent stack
(``launcher.stack``: the mission as ``d3arc run`` runs it, its roles forked from a launcher that
imported everything once per worker), or as a ``d3arc run`` process of its own, exactly as a person
would start it. The scenario is resolved by the runner (so a worker on another machine needs the
project installed, not the runner's files). Nothing here raises: every way a mission can end
becomes a record, and the runner decides what to keep."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from launcher.supervisor import die_with_parent, supervised_environment

from .store import METRICS, robot_metrics

# Lines of the mission's console (d3arc run's stdout and stderr) kept in a failed mission's record:
# d3arc run ends by naming the role that failed, with the tail of that role's log.
TAIL_LINES = 25
# d3arc run's status after SIGINT: the mission was stopped, not failed, and runs again next time.
INTERRUPTED = 130
# Marks a folder whose d3arc run is alive: {"host", "pid"}; a runner started again waits for it.
RUNNING = ".running"


def _tail(path: Path, lines: int = TAIL_LINES) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return ""


# The worker's stacks: one per thread that runs missions (a worker started with --nthreads N runs N
# missions at once, each on its own stack; Dask keeps those threads for the worker's life).
_stacks: dict[int, object] = {}
_stacks_lock = threading.Lock()


def _thread_stack(python: str):
    """This thread's persistent stack, started on its first mission (or again after one died)."""
    from launcher.stack import Stack

    me = threading.get_ident()
    with _stacks_lock:
        stack = _stacks.pop(me, None)
    if stack is not None and (not stack.alive or stack.python != python):
        stack.close()
        stack = None
    if stack is None:
        stack = Stack(python, env=supervised_environment(None), die_with=die_with_parent)
    with _stacks_lock:
        _stacks[me] = stack
    return stack


def close_stack() -> None:
    """End the worker's stacks and wait for them (a worker closing normally)."""
    with _stacks_lock:
        stacks = list(_stacks.values())
        _stacks.clear()
    for stack in stacks:
        stack.close()


def _on_stack(record: dict, out: Path, scenario: Path, *, python: str, flavour: str, wall_limit_s: float,
              models: str | None, verbose: bool) -> tuple[int | None, dict]:
    """Run the mission on this thread's stack: (d3arc run's exit status or None if the stack died,
    the record's stack fields)."""
    from launcher.stack import StackGone

    try:
        stack = _thread_stack(python)
    except StackGone as exc:
        return None, {"error": str(exc)}
    (out / RUNNING).write_text(json.dumps({"host": record["host"], "pid": stack.pid}), encoding="utf-8")
    try:
        reply = stack.run(out / "scenario.toml", out, flavour=flavour, wall_limit_s=wall_limit_s, models=models,
                          verbose=verbose)
    except StackGone as exc:
        with _stacks_lock:
            _stacks.pop(threading.get_ident(), None)
        stack.close()
        return None, {"error": f"the worker's mission stack died: {exc}"}
    finally:
        (out / RUNNING).unlink(missing_ok=True)
    return int(reply["status"]), {"stack": {"pid": stack.pid, "mission": int(reply.get("mission", 0))}}


def _alone(record: dict, out: Path, argv: list[str]) -> tuple[int | None, dict]:
    """Run the mission as a ``d3arc run`` process of its own: (its exit status, error fields)."""
    running = out / RUNNING
    try:
        with open(out / "run.log", "wb") as log:
            # Its own session: the terminal's Ctrl-C goes to the runner, which stops the missions.
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    preexec_fn=die_with_parent, start_new_session=True,
                                    env=supervised_environment(None))
            running.write_text(json.dumps({"host": record["host"], "pid": proc.pid}), encoding="utf-8")
            return proc.wait(), {}
    except OSError as exc:
        return None, {"error": f"could not start d3arc run: {exc}"}
    finally:
        running.unlink(missing_ok=True)


def run_mission(mission_id: str, folder: str, scenario_toml: str, *, flavour: str = "px4",
                wall_limit_s: float = 900.0, keep_tlogs: bool = False, verbose: bool = False,
                python: str | None = None, models: str | None = None, persistent: bool = True) -> dict:
    """Run one mission into ``folder`` and return its record (``status`` ``ok`` or ``failed``);
    ``models`` is d3arc run's ``--models`` (None: its default, the shipped networks); ``persistent``:
    on the worker's persistent stack (else a ``d3arc run`` process of its own)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "scenario.toml"
    scenario.write_text(scenario_toml, encoding="utf-8")
    console = out / "run.log"
    python = python or sys.executable
    record = {"id": mission_id, "host": socket.gethostname(), "worker": _worker_name()}
    t0 = time.monotonic()
    if persistent:
        status, extra = _on_stack(record, out, scenario, python=python, flavour=flavour, wall_limit_s=wall_limit_s,
                                  models=models, verbose=verbose)
    else:
        argv = [python, "-m", "launcher.cli", "run", "--scenario", str(scenario), "--out", str(out),
                "--flavour", flavour, "--wall-limit", f"{wall_limit_s:g}", *(["-v"] if verbose else []),
                *(["--models", models] if models else [])]
        status, extra = _alone(record, out, argv)
    record.update(extra)
    record["wall_s"] = time.monotonic() - t0
    if status is None:
        return {**record, "status": "failed", "log_tail": _tail(console)}
    if status == INTERRUPTED:
        return {**record, "status": "interrupted"}
    if not keep_tlogs:
        for tlog in out.glob("vehicle*.tlog"):
            tlog.unlink(missing_ok=True)
    summary_path = out / "summary.json"
    if status == 0 and summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            return {**record, "status": "failed", "error": f"unreadable summary.json: {exc}",
                    "log_tail": _tail(console)}
        return {**record, "status": "ok", "metrics": {k: summary.get(k) for k in METRICS},
                "robots": robot_metrics(summary),
                "lost_robots": sorted(int(r) for r, v in summary.get("robots", {}).items() if v.get("lost"))}
    reason = (f"d3arc run was killed by signal {signal.Signals(-status).name}" if status < 0
              else f"d3arc run exited with status {status}")
    if status == 0:
        reason += " without a summary.json"
    return {**record, "status": "failed", "error": reason, "log_tail": _tail(console)}
