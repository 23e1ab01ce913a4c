"""One mission as processes: the roles started and watched until the mission ends, what they wrote
reported (``d3arc run`` is its command).

The mission ends when the RC exits after writing summary.json, on Ctrl-C or SIGTERM (the RC is asked to
stop and writes what it has), when an essential role dies (named, with the tail of its log), when the
mission clock stalls, or at the wall-time limit. ``MissionRun.run()`` returns the exit status: 0 finished
mission, 1 a role died or the RC wrote no summary, 130 interrupted.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path

from uav_agent import exits

from d3arc.config import dumps
from d3arc.decision.rfnn import NETWORKS_DIR
from d3arc.metrics import save_summary
from launcher.clock_watch import ClockWatch, stall_report
from launcher.console import Progress, print_summary, xyz
from launcher.ports import pick_ports, wait_listening
from launcher.roles import base_station_of, role_commands, role_environment
from launcher.supervisor import JsonlFollower, Role, Supervisor, exit_text, read_tail

# Wall seconds the roles get to start: flight-sim's router must listen before clients can connect.
ROUTER_START_S = 60.0
# Wall seconds the RC gets, after being asked to stop, to write its summary.
STOP_GRACE_S = 15.0


class MissionRun:
    """One mission as processes. ``run()`` returns the exit status. ``zenoh_port``: the router's port
    (default: a free one); ``verbose``: the roles log at debug level; ``progress``: print the live
    progress lines on ``stdout`` (the summary is printed either way); ``launcher``: a role launcher
    that outlives the mission (a persistent stack's, ``launcher.stack``) to fork the roles from,
    flight-sim too when it preloaded flight-sim's modules."""

    def __init__(self, config, out: Path, *, models: str = str(NETWORKS_DIR), flavour: str = "px4",
                 wall_limit_s: float | None = None, spawn: str | None = None, stdout=sys.stdout,
                 stderr=sys.stderr, python: str = sys.executable, env: dict | None = None, prefork: bool = True,
                 zenoh_port: int | None = None, verbose: bool = False, progress: bool = True, launcher=None):
        self.config, self.out = config, out
        self.launcher = launcher
        self.spawn = spawn
        self.zenoh_port, self.verbose, self.show_progress = zenoh_port, verbose, progress
        self.roles: list[Role] = []
        self.wall_limit_s = wall_limit_s
        self.models, self.flavour = models, flavour
        self.stdout, self.stderr = stdout, stderr
        self.python, self.env = python, env or {}
        self.prefork = prefork
        self.supervisor: Supervisor | None = None
        self.summary: dict | None = None
        self.wall_s = 0.0
        self.ports: dict[str, int] = {}
        self._session = None
        self._clock: ClockWatch | None = None

    def _say(self, text: str) -> None:
        print(f"[d3arc] {text}", file=self.stderr, flush=True)

    def _zenoh(self):
        if self._session is None:
            from comms.session import open_client
            self._session = open_client(self.ports["zenoh"])
        return self._session

    def _ask_rc_to_stop(self) -> None:
        from comms.keys import Keys
        from comms.messages import MissionControl

        msg = MissionControl(command="stop", mission=self.config.mission.name, reason="operator (d3arc run)")
        self._zenoh().put(Keys(self.config.mission.name).control(), msg.encode())

    def _leave_for(self, robot: int) -> None:
        """An agent that died before it joined the mission clock would hold it at its barrier for ever:
        leave the lockstep on its behalf (a no-op for one the time master has already dropped)."""
        from comms.keys import Keys, uav_node
        from comms.messages import TimeRequest

        node = uav_node(robot)
        req = TimeRequest(participant=node, epoch=0, until_s=math.inf, wake_on_message=False, sent=0, received=0,
                          notes={}, leave=True)
        self._zenoh().put(Keys(self.config.mission.name).clock_request(node), req.encode())

    def run(self) -> int:
        cfg = self.config
        out = self.out
        out.mkdir(parents=True, exist_ok=True)
        scenario = out / "scenario.toml"
        scenario.write_text(dumps(cfg), encoding="utf-8")
        for stale in ("mission.jsonl", "summary.json"):
            (out / stale).unlink(missing_ok=True)
        self.ports = pick_ports(cfg.mission.robots, zenoh=self.zenoh_port)
        bs = base_station_of(cfg)
        roles = role_commands(cfg, scenario, out, self.ports, models=self.models, flavour=self.flavour,
                              rc_position=bs, spawn=self.spawn, verbose=self.verbose, python=self.python)
        self.roles = roles
        sim, rc, agents = roles[0], roles[1], roles[2:]
        if self.launcher is not None and "flight_sim.app" in self.launcher.preload:
            sim.preloaded = True
        env = role_environment(self.env)
        progress = Progress(cfg.mission.robots, self.stdout if self.show_progress else None)
        follower = JsonlFollower(out / "mission.jsonl")
        wall0 = self._wall0 = time.monotonic()
        status = 1
        previous = signal.signal(signal.SIGTERM, _interrupt) if _main_thread() else None
        self._say(f"mission {cfg.mission.name!r}, {cfg.mission.robots} robots, strategy {cfg.mission.strategy}, "
                  f"seed {cfg.mission.seed} -> {out}/ (Zenoh port {self.ports['zenoh']}, MAVLink udp "
                  f"{self.ports['base']}+i / {self.ports['listen']}+i, base station {xyz(bs)})")
        with Supervisor(out / "logs", out=self.stderr, env=env, launcher=self.launcher,
                        preload_python=self.python if self.prefork else None) as sup:
            self.supervisor = sup
            try:
                # All at once: the roles' start-up (Python, torch, the CNNs) is CPU work that fills the
                # second core while flight-sim builds its world; their Zenoh clients wait for its router
                # (comms.session.CLIENT_CONNECT_WAIT_S) and the agents' MAVSDK for its heartbeats.
                for role in (sim, rc, *agents):
                    sup.start(role)
                if not wait_listening(self.ports["zenoh"], sim, ROUTER_START_S):
                    sup.check()
                    self._say(f"flight-sim did not open its Zenoh router on port {self.ports['zenoh']}; "
                              f"see {sim.log_path}")
                    return 1
                from comms.keys import Keys
                self._clock = ClockWatch(self._zenoh(), Keys(cfg.mission.name))
                status = self._watch(sup, sim, rc, agents, progress, follower)
            except KeyboardInterrupt:
                status = self._interrupted(sup, rc, progress, follower)
            finally:
                self.wall_s = time.monotonic() - wall0
                for rec in follower.read():
                    progress.feed(rec)
                # A second stop signal (Ctrl-C again, a campaign runner stopping what an earlier one
                # left) must not cut the roles' stop short: they are in sessions of their own and would
                # be orphaned, flight-sim waiting for ever for participants that never join.
                held = _hold_stop_signals()
                try:
                    sup.close()
                finally:
                    _release_stop_signals(held)
                if self._clock is not None:
                    self._clock.close()
                if self._session is not None:
                    try:
                        self._session.close()
                    except Exception:
                        pass
                if previous is not None:
                    signal.signal(signal.SIGTERM, previous)
        self._report_end(agents)
        return status

    def _watch(self, sup: Supervisor, sim: Role, rc: Role, agents: list[Role], progress: Progress,
               follower) -> int:
        dead_agents: set[int] = set()
        grace = None
        while True:
            for rec in follower.read():
                progress.feed(rec)
            rc_status = rc.process.poll()
            if rc_status is not None:
                if rc_status == 0 and (self.out / "summary.json").is_file():
                    return 0
                sup.check()
                self._say(f"rc-station ended without a summary (exit status {rc_status})")
                return 1
            if progress.ended and not sim.reported_dead and sim.process.poll() == 0:
                # The mission is over and flight-sim left with the last participant, as it should: the
                # RC is writing its summary.
                sim.reported_dead = True
                grace = grace or time.monotonic() + STOP_GRACE_S
            fatal = sup.check()
            for i, a in enumerate(agents):
                if a.reported_dead and i not in dead_agents:
                    dead_agents.add(i)
                    if a.process.returncode != 0:
                        self._say(f"robot {i}'s agent is gone; the mission goes on with the others")
                        try:
                            self._leave_for(i)
                        except Exception as e:
                            self._say(f"could not release robot {i} from the mission clock: {e}")
            if fatal is rc and rc.process.poll() == 0 and (self.out / "summary.json").is_file():
                # The RC finished between the poll above and this check: a finished mission.
                return 0
            if fatal is not None:
                self._say(f"{fatal.name} is essential: ending the mission")
                return 1
            if len(dead_agents) == len(agents) and not progress.ended \
                    and any(a.process.returncode != 0 for a in agents):
                # Nobody is left to fly: a mission whose agents all died before its first timestep
                # would otherwise wait for ever, its time limit counting from that timestep.
                self._say("every robot's agent is gone: ending the mission")
                self._stop_rc(rc, progress, follower)
                return 1
            if self._clock.stalled() and not progress.ended:
                self._say(stall_report(self._clock, sim.log_path))
                self._stop_rc(rc, progress, follower)
                return 1
            if self.wall_limit_s is not None and time.monotonic() - self._wall0 > self.wall_limit_s:
                self._say(f"--wall-limit: {self.wall_limit_s:g} s of wall time are up")
                self._stop_rc(rc, progress, follower)
                return 1
            if grace is not None and time.monotonic() > grace:
                self._say(f"the mission ended but rc-station has not exited {STOP_GRACE_S:.0f} s later")
                return 1
            time.sleep(0.2)

    def _interrupted(self, sup: Supervisor, rc: Role, progress: Progress, follower) -> int:
        self._say("interrupted")
        self._stop_rc(rc, progress, follower)
        return 130

    def _stop_rc(self, rc: Role, progress: Progress, follower) -> None:
        """Ask the RC to end the mission now ("stopped") and give it a moment to write its summary."""
        if rc.process is None or rc.process.poll() is not None:
            return
        self._say("asking the RC to end the mission and write its summary")
        try:
            self._ask_rc_to_stop()
            deadline = time.monotonic() + STOP_GRACE_S
            while rc.process.poll() is None and time.monotonic() < deadline:
                for rec in follower.read():
                    progress.feed(rec)
                time.sleep(0.1)
        except (KeyboardInterrupt, Exception) as e:
            if not isinstance(e, KeyboardInterrupt):
                self._say(f"could not reach the RC: {e}")

    def _report_end(self, agents: list[Role]) -> None:
        path = self.out / "summary.json"
        if path.is_file():
            try:
                self.summary = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as e:
                self._say(f"cannot read {path}: {e}")
        if self.summary is not None and say_why_robots_were_lost(self.summary, agents):
            # The RC only saw a robot's token go; why it went is known here, from the agent's exit.
            save_summary(self.summary, path)
        if self.summary is not None:
            print_summary(self.summary, self.wall_s, self.stdout)
            print(f"  wrote {self.out}/mission.jsonl, summary.json, scenario.toml, vehicle*.tlog; role logs in "
                  f"{self.out}/logs/", file=self.stdout, flush=True)
        else:
            self._say(f"no summary.json in {self.out} (after {self.wall_s:.1f} s wall)")


# uav-agent's exit statuses (uav_agent/cli.py) that say why a robot left the mission.
def say_why_robots_were_lost(summary: dict, agents: list[Role]) -> bool:
    """Give each robot the summary marks as lost a ``lost_because``, unless the RC heard it from the
    robot itself (``RobotOut``): how its agent ended (its exit status, or the signal that killed it)
    and the agent's own last word on it (a crash names what the autopilot said). Returns whether
    anything was added."""
    robots = summary.get("robots") or {}
    added = False
    for i, agent in enumerate(agents):
        details = robots.get(str(i))
        if not details or not details.get("lost") or details.get("lost_because") \
                or agent.process is None or agent.process.returncode is None:
            continue
        rc = agent.process.returncode
        said = [ln.split(exits.OUT_OF_MISSION, 1)[1].strip() for ln in read_tail(agent.log_path).splitlines()
                if exits.OUT_OF_MISSION in ln] if agent.log_path is not None else []
        if rc == 0:
            details["lost_because"] = "agent ended" + (f": {said[-1]}" if said else "")
        elif rc in exits.MEANING:
            details["lost_because"] = exits.out_reason(rc, said[-1] if said else "")
        else:
            details["lost_because"] = exit_text(rc) + (f": {said[-1]}" if said else "")
        added = True
    return added


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def _hold_stop_signals() -> dict:
    """Ignore SIGINT and SIGTERM for a while (main thread only); returns what to put back."""
    if not _main_thread():
        return {}
    return {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}


def _release_stop_signals(held: dict) -> None:
    for sig, handler in held.items():
        signal.signal(sig, handler)


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()
