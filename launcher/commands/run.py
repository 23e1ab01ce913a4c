"""``d3arc run [SCENARIO] [--set key=value ...] [--out DIR]``: one mission, every role a process.

    d3arc run                                  # the default scenario, into out/<mission>-<seed>/
    d3arc run my.toml --set mission.robots=3 --out runs/three

The configuration is resolved once and written to ``DIR/scenario.toml``; every role reads that file.
Roles (separate OS processes, each in its own process group, logs in ``DIR/logs/``):

    flight-sim --lockstep   the vehicles, the world, the Zenoh router, the radio, the mission clock,
                            the cameras; tlogs into DIR                                      (essential)
    rc-station              decisions, remote detection, mission.jsonl and summary.json      (essential)
    uav-agent --id I        one per robot; one that dies is reported and the mission goes on

Ports are free loopback ports picked per run (the Zenoh router's TCP port, 2N UDP ports for MAVLink,
no GCS port), so that runs and tests side by side do not meet. The mission ends when the RC exits
after writing summary.json, on Ctrl-C (the RC is asked to stop and writes what it has), or when an
essential role dies (named, with the tail of its log). Exit status: 0 finished mission, 1 a role
died or the RC wrote no summary, 2 bad scenario, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import socket
import sys
import time
from pathlib import Path

from uav_agent import exits

from d3arc.config import dumps, load
from d3arc.metrics import save_summary
from launcher.supervisor import JsonlFollower, Role, Supervisor, exit_text
from d3arc.config import add_scenario_options

# Wall seconds the roles get to start: flight-sim's router must listen before clients can connect.
ROUTER_START_S = 60.0
# Wall seconds the RC gets, after being asked to stop, to write its summary.
STOP_GRACE_S = 15.0
# Wall seconds without a grant, once the mission clock runs, after which the mission counts as stuck.
STALL_S = 15.0


# ------------------------------------------------------------------------------------------ ports
def _tcp_free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_block_free(first: int, count: int) -> bool:
    socks = []
    try:
        for port in range(first, first + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def pick_ports(robots: int, rng: random.Random | None = None) -> dict[str, int]:
    """A free Zenoh router port and a free block of 2N UDP ports: vehicle i sends to ``base + i`` (where
    its agent listens) and listens on ``listen + i``. The ephemeral range is avoided for the block, so
    that an outgoing connection of another program does not take a port between the check and the use."""
    rng = rng or random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 32000 - 2 * robots)
        if _udp_block_free(base, 2 * robots):
            return {"zenoh": _tcp_free_port(), "base": base, "listen": base + robots}
    raise RuntimeError("found no free block of UDP ports on 127.0.0.1 in 20000..32000")


def _wait_listening(port: int, role: Role, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if role.process.poll() is not None:
            return False
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False


# ------------------------------------------------------------------------------------------ roles
def role_commands(config, scenario: Path, out: Path, ports: dict[str, int], *, models: str, flavour: str,
                  rc_position: tuple[float, float, float], spawn: str | None = None,
                  python: str = sys.executable) -> list[Role]:
    """flight-sim, rc-station and one uav-agent per robot, as they would be typed in separate terminals."""
    n = config.mission.robots
    sim = Role("flight-sim", [python, "-m", "flight_sim.cli", "--lockstep", "--vehicles", str(n),
                              "--scenario", str(scenario), "--flavour", flavour, "--zenoh-port", str(ports["zenoh"]),
                              "--base-port", str(ports["base"]), "--listen-port", str(ports["listen"]),
                              "--gcs-port", "0", "--tlog-dir", str(out), *(["--spawn", spawn] if spawn else [])])
    # The RC and the agents load the CNNs (torch): they may be forked from a launcher that imported it
    # once. flight-sim needs no torch and starts on its own at once.
    rc = Role("rc-station", [python, "-m", "rc_station.cli", "--scenario", str(scenario), "--out", str(out),
                             "--port", str(ports["zenoh"]), "--models", models], preloaded=True)
    xyz = ",".join(f"{c:.3f}" for c in rc_position)
    agents = [Role(f"uav-agent-{i}", [python, "-m", "uav_agent.cli", "--id", str(i), "--scenario", str(scenario),
                                      "--flavour", flavour, "--zenoh-port", str(ports["zenoh"]),
                                      "--autopilot", f"udpin://127.0.0.1:{ports['base'] + i}",
                                      "--sysid", str(i + 1), f"--rc-position={xyz}", "--models", models],
                   essential=False, preloaded=True)
              for i in range(n)]
    return [sim, rc, *agents]


def base_station_of(config) -> tuple[float, float, float]:
    """Where the RC stands (the world's drawn base-station site), for the agents' distance and rate."""
    from flight_sim.world import World

    return tuple(float(c) for c in World.from_config(config).base_station[:3])


# ------------------------------------------------------------------------------------------ progress
class Progress:
    """mission.jsonl records -> one compact line per timestep and per event."""

    def __init__(self, robots: int, out=sys.stdout):
        self.out = out
        self.phase = {r: "start" for r in range(robots)}
        self.decision = {r: "-" for r in range(robots)}
        self.scs = {r: 0.0 for r in range(robots)}
        self.cfa = set()
        self.lost = set()
        self.offloads = self.onboard = self.cfa_calls = self.timesteps = 0
        self.ended = False

    def _line(self, t, text: str) -> None:
        when = f"{t:8.1f} s" if isinstance(t, (int, float)) else " " * 10
        print(f"[{when}] {text}", file=self.out, flush=True)

    def _robots(self) -> str:
        parts = []
        for r in sorted(self.phase):
            if r in self.lost:
                parts.append(f"r{r}:lost")
                continue
            tag = "+cfa" if r in self.cfa else ""
            # What the robot did last (its stage-2 decision and SCS) and what it is doing now.
            parts.append(f"r{r}:{self.decision[r]}{tag} {self.scs[r]:.2f}>{self.phase[r]}")
        return "  ".join(parts)

    def feed(self, rec: dict) -> None:
        kind = rec.get("type")
        t = rec.get("t")
        if kind == "mission_start":
            limited = rec.get("limited") or []
            self._line(t, f"mission {rec.get('mission')!r}: {rec.get('robots')} robots, strategy "
                          f"{rec.get('strategy')}, seed {rec.get('seed')}, time limit {rec.get('time_limit_s')} s"
                          f"{', limited-detection ' + str(limited) if limited else ''}")
        elif kind == "command":
            r = rec.get("robot")
            if r in self.phase:
                self.phase[r] = "hover" if rec.get("kind") == "hover" else "move"
        elif kind == "report":
            r = rec.get("robot")
            if r in self.phase:
                self.phase[r] = "ready"
                self.decision[r] = rec.get("decision") or "took-off"
                self.scs[r] = float(rec.get("scs") or 0.0)
                (self.cfa.add if rec.get("in_cfa") else self.cfa.discard)(r)
                if rec.get("task_k", 0) > 0:
                    if rec.get("decision") == "offload":
                        self.offloads += 1
                    elif rec.get("decision"):
                        self.onboard += 1
        elif kind == "timestep":
            self.timesteps += 1
            self._line(rec.get("t_end"), f"k={rec.get('k'):<3} T={rec.get('duration_s', 0.0):5.1f} s "
                                         f"eta={rec.get('eta_k', 0.0):.3f}  {self._robots()}")
        elif kind == "remote_detection":
            capped = " (capped)" if rec.get("capped") else ""
            self._line(t, f"offload: robot {rec.get('robot')} window of task {rec.get('task_k')} "
                          f"({rec.get('frames')} frames) -> RC SCS {rec.get('scs', 0.0):.3f}{capped}")
        elif kind == "cfa":
            self.cfa_calls += 1
            relayed = rec.get("relayed_to") or []
            self._line(t, f"CFA: robot {rec.get('sender')} calls for aid at "
                          f"{_xyz(rec.get('position'))} (SCS {rec.get('confidence', 0.0):.3f})"
                          f"{', relayed to ' + str(relayed) if relayed else ''}"
                          f"{'' if rec.get('active', True) else ' (ignored: this strategy has no CFA)'}")
        elif kind == "cfa_exit":
            self.cfa.discard(rec.get("robot"))
            self._line(t, f"CFA: robot {rec.get('robot')} reached the region and leaves the CFA")
        elif kind == "robot_lost":
            self.lost.add(rec.get("robot"))
            self._line(t, f"robot {rec.get('robot')} lost (its presence went away); the mission goes on")
        elif kind == "link_notice":
            self._line(t, f"link: {rec.get('topic')} to {rec.get('dest')} not delivered: {rec.get('reason')}")
        elif kind == "mission_end":
            self.ended = True
            by = rec.get("completed_by")
            self._line(t, f"mission end: {rec.get('reason')}{f' (robot {by})' if by is not None else ''}, "
                          f"success {rec.get('success')}, {rec.get('k')} timesteps")


def _xyz(p) -> str:
    try:
        return "(" + ", ".join(f"{float(c):.0f}" for c in p) + ")"
    except (TypeError, ValueError):
        return str(p)


def print_summary(summary: dict, wall_s: float, out=sys.stdout) -> None:
    def f(v, unit=""):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.2f}{unit}"
        return f"{v}{unit}"

    dur = summary.get("mission_duration_s") or 0.0
    ratio = dur / wall_s if wall_s > 0 else math.inf
    print("summary:", file=out)
    print(f"  end {summary.get('end_reason')}, success {summary.get('success')}, false positive "
          f"{f(summary.get('false_positive'))}, time limit reached {summary.get('time_limit_reached')}", file=out)
    print(f"  mission {f(dur, ' s')} (simulated) in {wall_s:.1f} s wall ({ratio:.1f}x real time); "
          f"TUFD {f(summary.get('tufd_s'), ' s')}, MSCS {f(summary.get('mscs'))}", file=out)
    print(f"  movement {f(summary.get('movement_time_s'), ' s')}, computation "
          f"{f(summary.get('computation_time_s'), ' s')}, transmission {f(summary.get('transmission_time_s'), ' s')}; "
          f"{summary.get('timesteps')} timesteps, {summary.get('cfa_calls')} CFA calls", file=out)
    for r, d in sorted((summary.get("robots") or {}).items(), key=lambda kv: int(kv[0])):
        lost = f"lost: {d['lost_because']}" if d.get("lost_because") else "lost"
        flags = [w for w, on in (("limited", d.get("limited_detection")), (lost, d.get("lost"))) if on]
        print(f"  robot {r}{' (' + ', '.join(flags) + ')' if flags else ''}: {d.get('tasks')} tasks, "
              f"{d.get('offloads')} offloaded, {d.get('onboard_full')} full + {d.get('onboard_quantized')} quantized "
              f"on board, max SCS {f(d.get('max_scs'))}, {d.get('cfa_steps')} CFA steps", file=out)


# ------------------------------------------------------------------------------------------ the run
class ClockWatch:
    """Follows the mission clock's grants (Zenoh ``clock`` key): a clock that stopped moving while every
    role is alive is a participant that never asks for time again, which only the log of flight-sim's
    time master names."""

    def __init__(self, session, keys):
        from comms.messages import TimeGrant, guarded

        self.t: float | None = None
        self.changed_wall = time.monotonic()
        self._sub = session.declare_subscriber(keys.clock(), guarded(self._on_grant, TimeGrant))

    def _on_grant(self, g) -> None:
        if self.t is None or g.t_s > self.t:
            self.t = g.t_s
            self.changed_wall = time.monotonic()

    def stuck_for(self) -> float:
        return 0.0 if self.t is None else time.monotonic() - self.changed_wall

    def close(self) -> None:
        self._sub.undeclare()


def _waiting_line(log_path: Path | None) -> str:
    if log_path is None:
        return ""
    lines = [ln for ln in _read_tail(log_path).splitlines() if "lockstep at" in ln and "waiting" in ln]
    return lines[-1].split(" WARNING ", 1)[-1] if lines else ""


def _read_tail(path: Path, size: int = 20000) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - size))
            return f.read().decode(errors="replace")
    except OSError:
        return ""


# glibc's malloc gives every large block back to the kernel when it is freed (a block over its mmap
# threshold, a heap top over its trim threshold), and the next allocation of that size faults the
# zeroed pages in again: a CNN window's activations (5-15 MB a layer) cost ~33 ms of system time per
# window that way (2 x 10 windows in one thread: 0.71-0.82 s of system time, 0.09-0.11 s with these;
# in a 3-robot mission an agent's CNN thread 0.43 -> 0.11 s). Larger thresholds keep that memory in
# the process for the next window; an environment that sets them itself wins.
MALLOC_TUNING = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(128 << 20),
                 "MALLOC_TOP_PAD_": str(64 << 20)}


def role_environment(extra: dict[str, str]) -> dict[str, str]:
    """What the roles' environment adds to d3arc run's own: one CNN thread per process (the roles share
    the machine's cores, and a fixed thread count keeps the confidences bit-identical from run to
    run) and MALLOC_TUNING; ``extra`` (the caller's) wins over both."""
    return {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", **MALLOC_TUNING, **extra}


class MissionRun:
    """One mission as processes. ``run()`` returns the exit status."""

    def __init__(self, config, out: Path, *, models: str = "models", flavour: str = "px4",
                 wall_limit_s: float | None = None, spawn: str | None = None, stdout=sys.stdout,
                 stderr=sys.stderr, python: str = sys.executable, env: dict | None = None, prefork: bool = True):
        self.config, self.out = config, out
        self.spawn = spawn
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
        self.ports = pick_ports(cfg.mission.robots)
        bs = base_station_of(cfg)
        roles = role_commands(cfg, scenario, out, self.ports, models=self.models, flavour=self.flavour,
                              rc_position=bs, spawn=self.spawn, python=self.python)
        self.roles = roles
        sim, rc, agents = roles[0], roles[1], roles[2:]
        env = role_environment(self.env)
        progress = Progress(cfg.mission.robots, self.stdout)
        follower = JsonlFollower(out / "mission.jsonl")
        wall0 = self._wall0 = time.monotonic()
        status = 1
        previous = signal.signal(signal.SIGTERM, _interrupt) if _main_thread() else None
        self._say(f"mission {cfg.mission.name!r}, {cfg.mission.robots} robots, strategy {cfg.mission.strategy}, "
                  f"seed {cfg.mission.seed} -> {out}/ (Zenoh port {self.ports['zenoh']}, MAVLink udp "
                  f"{self.ports['base']}+i / {self.ports['listen']}+i, base station {_xyz(bs)})")
        with Supervisor(out / "logs", out=self.stderr, env=env,
                        preload_python=self.python if self.prefork else None) as sup:
            self.supervisor = sup
            try:
                # All at once: the roles' start-up (Python, torch, the CNNs) is CPU work that fills the
                # second core while flight-sim builds its world; their Zenoh clients wait for its router
                # (comms.session.CLIENT_CONNECT_WAIT_S) and the agents' MAVSDK for its heartbeats.
                for role in (sim, rc, *agents):
                    sup.start(role)
                if not _wait_listening(self.ports["zenoh"], sim, ROUTER_START_S):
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
                sup.close()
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
            if fatal is not None:
                self._say(f"{fatal.name} is essential: ending the mission")
                return 1
            if self._clock.stuck_for() > STALL_S and not progress.ended:
                why = _waiting_line(sim.log_path)
                self._say(f"the mission clock has not moved for {STALL_S:.0f} s (wall) at {self._clock.t:.3f} s"
                          f"{': ' + why if why else ''}")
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
        said = [ln.split(exits.OUT_OF_MISSION, 1)[1].strip() for ln in _read_tail(agent.log_path).splitlines()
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


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def default_out(config) -> Path:
    return Path("out") / f"{config.mission.name}-{config.mission.seed}"


def _run(args: argparse.Namespace) -> int:
    config = load(args.scenario, args.overrides)
    out = Path(args.out) if args.out else default_out(config)
    return MissionRun(config, out, models=args.models, flavour=args.flavour, wall_limit_s=args.wall_limit,
                      spawn=args.spawn, prefork=args.prefork).run()


def register(sub) -> None:
    p = sub.add_parser("run", help="run one mission: flight-sim, rc-station and N uav-agents as processes",
                       description=__doc__.split("\n\n")[0])
    add_scenario_options(p, flag=None)
    p.add_argument("--out", metavar="DIR", help="output folder (default: out/<mission name>-<seed>)")
    p.add_argument("--models", metavar="DIR", default="models",
                   help="trained networks for the d3arc/d3ar strategies (default: models)")
    p.add_argument("--flavour", choices=("px4", "ardupilot"), default="px4",
                   help="the autopilot the simulated vehicles imitate and the agents speak to (default px4)")
    p.add_argument("--spawn", metavar="X,Y[;X,Y...]",
                   help="where the vehicles stand at the start, world ENU metres (default: near the base station)")
    p.add_argument("--wall-limit", type=float, default=None, metavar="S",
                   help="give up after S wall seconds (the RC is asked to stop and write its summary; exit 1)")
    p.add_argument("--no-prefork", dest="prefork", action="store_false",
                   help="start the RC and the agents as fresh interpreters, each importing torch itself, instead "
                        "of forking them from one launcher that imported it once (launcher.prefork)")
    p.set_defaults(func=_run)
