"""The campaign runner: plan, resume, submit every mission to Dask, record each as it finishes.

The engine is Dask distributed. By default a ``LocalCluster`` on 127.0.0.1 with ``workers`` worker
processes of one thread each; with ``address`` the runner joins a running scheduler instead
(``dask scheduler`` / ``dask worker``, dask-jobqueue, dask-kubernetes) and uses whatever workers it
has. Each mission asks for ``cpus_per_mission`` of the workers' ``CPU`` resource, so a worker started
with ``--resources CPU=8`` runs four 2-CPU missions at once and the scheduler packs them by itself.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, TextIO

from d3arc.config import dumps, load

from . import task
from .plan import CampaignRequest, PlannedMission, plan
from .store import CampaignError, CampaignStore

# Dask's scheduler tries a task again on another worker when the one running it dies; a mission that
# took down its worker this many times is recorded as failed instead of taking down more.
ALLOWED_WORKER_DEATHS = 2
# Wall seconds the runner waits for a worker that can run a mission to join the scheduler.
WORKER_WAIT_S = 120.0
# Wall seconds a mission left running by an earlier runner gets to stop after SIGINT (the RC's
# summary grace and the roles' stop, launcher.mission) before it is killed.
ORPHAN_STOP_S = 45.0


@dataclass
class Options:
    workers: int = 1
    address: str | None = None
    cpus_per_mission: float = 2.0
    wall_limit_s: float = 900.0
    retry_failed: bool = False
    keep_tlogs: bool = False
    progress: bool = True
    verbose: bool = False
    # The trained networks every mission loads (d3arc run --models); None: d3arc run's default.
    models: str | None = None
    # Each worker runs its missions on a persistent stack (launcher.stack); False: a d3arc run each.
    persistent: bool = True


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def stop_orphans(store: CampaignStore, missions: list[PlannedMission], out: TextIO) -> None:
    """Stop the missions an earlier runner on this host left running (its workers died with it, and
    their missions got SIGINT; a worker that was SIGKILLed before that leaves them to us)."""
    host = socket.gethostname()
    for m in missions:
        marker = store.mission_dir(m) / task.RUNNING
        try:
            info = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        pid = int(info.get("pid", 0))
        if info.get("host") != host or pid <= 0 or not _alive(pid):
            continue
        print(f"[campaign] {m.id}: stopping the d3arc run (pid {pid}) an earlier runner left", file=out)
        try:
            os.killpg(pid, signal.SIGINT)
        except ProcessLookupError:
            continue
        deadline = time.monotonic() + ORPHAN_STOP_S
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        if _alive(pid):
            os.killpg(pid, signal.SIGKILL)


class _Tally:
    """Finished, failed and successful missions, overall and per setup, and the rate they come at."""

    def __init__(self):
        self.t0 = time.monotonic()
        self.done = self.failed = self.succeeded = 0
        self.per_setup: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])  # ok, failed, successes

    def add(self, mission: PlannedMission, record: dict, *, new: bool) -> None:
        row = self.per_setup[mission.setup_text()]
        if record["status"] == "ok":
            row[0] += 1
            metrics = record.get("metrics") or {}
            # The paper's MSR leaves out successes that were false positives.
            success = bool(metrics.get("success")) and not metrics.get("false_positive")
            row[2] += success
            self.succeeded += success and new
        else:
            row[1] += 1
            self.failed += new
        self.done += new

    def rate_per_hour(self) -> float:
        elapsed = time.monotonic() - self.t0
        return self.done / elapsed * 3600.0 if elapsed > 0 and self.done else 0.0

    def postfix(self) -> str:
        ok = self.done - self.failed
        success = f"{self.succeeded / ok:.0%}" if ok else "-"
        return f"failed {self.failed}, success {success}, {self.rate_per_hour():.1f} missions/h"


def _engine(options: Options, out: TextIO):
    import dask
    from distributed import Client, LocalCluster

    if not options.verbose:
        # The engine's own INFO lines (workers starting and closing) drown the campaign's.
        logging.getLogger("distributed").setLevel(logging.WARNING)

    if options.address:
        client = Client(options.address, timeout="30s")
        return client, None
    # The scheduler reads this when it starts; a scheduler of one's own sets it in its own config. The
    # workers' statistical profiler (every 10 ms) and system monitor (every 0.5 s) cost about 0.5 s of
    # CPU per 20 s mission that the mission's roles want: nobody reads them here.
    dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_WORKER_DEATHS,
                     "distributed.worker.profile.enabled": False,
                     "distributed.admin.system-monitor.interval": "5s"})
    cluster = LocalCluster(n_workers=options.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, resources={"CPU": options.cpus_per_mission},
                           memory_limit=0, silence_logs=logging.ERROR,
                           preload=["launcher.campaign.worker"])
    return Client(cluster), cluster


def _wait_for_workers(client, cpus: float, wait_s: float, out: TextIO) -> None:
    """Until a worker that can run a mission has joined the scheduler (workers of a cluster may come
    up after the runner), or ``wait_s`` passes."""
    deadline = time.monotonic() + wait_s
    said = False
    while True:
        workers = client.scheduler_info().get("workers", {})
        able = [w for w in workers.values() if w.get("resources", {}).get("CPU", 0) >= cpus]
        if able:
            break
        if time.monotonic() > deadline:
            raise CampaignError(
                f"no worker of the scheduler offers CPU={cpus:g} after {wait_s:.0f} s (workers: {len(workers)}); "
                f"start workers with `dask worker ADDRESS --resources CPU={cpus:g}` or lower "
                f"campaign.cpus_per_mission")
        if not said:
            print(f"[campaign] waiting for a worker with CPU={cpus:g} ({len(workers)} connected)", file=out)
            said = True
        time.sleep(0.5)
    print(f"[campaign] {len(able)} worker(s) can run missions "
          f"({', '.join(sorted(w.get('host', w['id']) for w in able))})", file=out)


def run(request: CampaignRequest, out_dir: Path, options: Options, *, stdout: TextIO = sys.stdout,
        stderr: TextIO = sys.stderr, on_record: Callable[[PlannedMission, dict, Path], bool] | None = None,
        done: Callable[[PlannedMission], bool] | None = None) -> int:
    """Run what is left of the campaign. Exit status: 0 every mission recorded (some may have failed)
    or ``on_record`` asked to stop, 1 the engine failed, 2 a bad request, 130 interrupted (what
    finished is kept). ``on_record(mission, record, folder)`` runs after each mission is recorded and
    returns True to stop the campaign there; ``done(mission)`` says a mission needs no run whatever the
    records say (a consumer that kept its result elsewhere)."""
    from distributed import as_completed
    from tqdm import tqdm

    missions = plan(request)
    store = CampaignStore(out_dir)
    store.open(request)
    records = store.records()
    by_id = {m.id: m for m in missions}
    todo = [m for m in missions
            if (m.id not in records or (options.retry_failed and records[m.id]["status"] == "failed"))
            and not (done is not None and done(m))]
    tally = _Tally()
    for m in missions:
        if m.id in records and m not in todo:
            tally.add(m, records[m.id], new=False)
    kept = len(missions) - len(todo)
    print(f"[campaign] {len(missions)} missions in {out_dir}: {kept} already recorded, {len(todo)} to run",
          file=stderr)
    if not todo:
        _report(store, missions, records, tally, stdout)
        return 0
    stop_orphans(store, todo, stderr)
    scenarios = {}
    for m in todo:
        scenarios[m.id] = dumps(load(request.scenario, m.overrides(request)))

    client, cluster = _engine(options, stderr)
    interrupted = False
    # SIGTERM (a scheduler's, or `kill` of a runner started in the background, where SIGINT is
    # ignored) stops as Ctrl-C does: what finished is kept, the rest runs again next time.
    previous = signal.signal(signal.SIGTERM, _terminate) if threading.current_thread() is threading.main_thread() \
        else None
    bar = tqdm(total=len(todo), unit="mission", file=stderr, disable=not options.progress, dynamic_ncols=True,
               desc="campaign")
    futures = {}
    try:
        _wait_for_workers(client, options.cpus_per_mission, WORKER_WAIT_S, stderr)
        # Seed by seed across the setups, in that order (Dask runs higher priorities first): a campaign
        # stopped early, or still running, has every setup at about the same count.
        index = {m.id: i for i, m in enumerate(missions)}
        order = sorted(todo, key=lambda m: (m.seed, index[m.id]))
        for rank, m in enumerate(order):
            folder = store.clear(m)
            fut = client.submit(task.run_mission, m.id, str(folder), scenarios[m.id], flavour=request.flavour,
                                wall_limit_s=options.wall_limit_s, keep_tlogs=options.keep_tlogs,
                                verbose=options.verbose, models=options.models, persistent=options.persistent,
                                key=f"mission-{request.token()}-{m.id}-{time.time_ns()}",
                                resources={"CPU": options.cpus_per_mission}, pure=False, priority=-rank)
            futures[fut] = m
        for fut in as_completed(futures):
            m = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # the task itself never raises: this is the engine (a lost worker)
                rec = {"id": m.id, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
            if rec["status"] == "interrupted":
                continue
            rec.update(seed=m.seed, setup=dict(m.setup), overrides=m.overrides(request))
            store.append(rec)
            records[m.id] = rec
            tally.add(m, rec, new=True)
            if rec["status"] == "failed":
                tqdm.write(f"[campaign] {m.id} failed: {rec.get('error', '')}", file=stderr)
            bar.update(1)
            bar.set_postfix_str(tally.postfix())
            store.write_csv(missions, records)
            if on_record is not None and on_record(m, rec, store.mission_dir(m)):
                break
    except KeyboardInterrupt:
        interrupted = True
        tqdm.write(f"[campaign] interrupted: {tally.done} missions of this run recorded, the rest run again "
                   f"with the same command", file=stderr)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        bar.close()
        try:
            # What is queued does not start; what runs on a scheduler's workers of its own runs out.
            client.cancel(list(futures))
        except Exception:
            pass
        try:
            client.close(timeout=10)
        finally:
            if cluster is not None:
                cluster.close(timeout=10)
    _report(store, [by_id[i] for i in by_id], records, tally, stdout)
    return 130 if interrupted else 0


def _terminate(_signum, _frame) -> None:
    raise KeyboardInterrupt


def _report(store: CampaignStore, missions: list[PlannedMission], records: dict, tally: _Tally,
            out: TextIO) -> None:
    store.write_csv(missions, records)
    print(f"\n{'setup':<48} {'done':>5} {'failed':>6} {'MSR':>6}", file=out)
    for setup, (ok, failed, successes) in tally.per_setup.items():
        msr = f"{successes / ok:.1%}" if ok else "-"
        print(f"{setup:<48} {ok:>5} {failed:>6} {msr:>6}", file=out)
    if tally.done:
        print(f"this run: {tally.done} missions in {time.monotonic() - tally.t0:.0f} s wall, "
              f"{tally.rate_per_hour():.1f} missions/h", file=out)
    print(f"records: {store.records_path}, {store.out / 'summary.csv'}", file=out)
