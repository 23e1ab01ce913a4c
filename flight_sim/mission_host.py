"""What flight-sim hosts for a mission in lockstep: the Zenoh router, the radio medium, the mission clock
and the cameras.

    host = MissionHost(sim, config, zenoh_port=7447)
    host.run(should_stop=lambda: False)      # until every participant has left, or should_stop()
    host.close()

Parts (comms/README.md, "Flight-sim (the master's owner)"):

- the Zenoh **router** every agent and the RC connect to (``comms.session.open_router``);
- the **LinkShaper** (the radio medium), with each robot at its vehicle's position and the RC at the
  world's base station; the simulator's own node ``sim`` hears what the RC broadcasts;
- the **TimeMaster**: participants ``rc`` and ``uav/<i>`` for every vehicle; it steps the physics
  (``Simulation.step_until``) with early release: each woken agent's vehicle first, and that agent's
  grant goes out as soon as its vehicle has reached the granted time (its pose recorded, its MAVLink
  sent), so that the agent works on the other core while the other vehicles step. Vehicles that could
  meet within a grant step interleaved, and their agents get the grant at its end (comms/clock.py,
  "Early release");
- one **camera queryable** per vehicle on ``uav/<i>/frames`` (``uav_agent/sensing.py``'s ``ZenohCamera``):
  parameters ``t0``, ``n``, ``fps``; the reply is an ``OffloadBatch`` of ``Frame`` records (JPEG + sim time,
  position, attitude, gimbal, ground-truth fire share), rendered with the world camera at the CNN input
  resolution (``sensing.render_width_px`` x ``render_height_px``) from the pose the vehicle had at ``t0``,
  by the camera worker (``camera/worker.py``), a child forked once the world is built, so that rendering
  runs beside the physics instead of taking turns with it on this interpreter's GIL;
- the presence token ``presence/sim``.

Before every participant has joined, no mission time passes (the clock's first call is a barrier), so
no physics frame runs and the vehicles would be silent. Agents connect to their autopilot *before*
they join the clock (MAVSDK waits for a heartbeat on the wall clock), so until then the host answers
MAVLink at mission time 0 and sends a heartbeat per wall second (``Simulation.keepalive``). Nothing it
does then moves a vehicle.

The MAVLink gate (docs/design.md#lockstep-traps): ``gate`` holds a step while a participant's
``mavlink_seq`` note (the MAVLink packets its agent has put on the wire) is ahead of what its
vehicle's endpoint has applied (``MavlinkEndpoint.applied_seq``), taking the vehicle's MAVLink input in
at the present mission time meanwhile. A participant without the note is not held: then the order of a setpoint and the next step
relies on loopback UDP arriving before the agent's Zenoh time request. While time is held the
simulation's own keepalive thread keeps each link's heartbeat going on the wall clock.

Limited-detection robots (``d3arc.decision.limited_detection_robots``, the same draw the RC and the
agents make) get a degraded camera (``Degradation.draw``: blur, glare or exposure) unless
``degrade_limited`` is off. That adds a physical reason to the paper's confidence cap, which the RC and
the agents still apply.
"""

from __future__ import annotations

import bisect
import collections
import logging
import math
import select
import threading
import time
from dataclasses import dataclass

from d3arc.channel import ChannelModel
from comms.keys import RC, SIM, Keys, uav_index, uav_node
from comms.link import LinkShaper
from comms.messages import DROPS, Frame, MissionControl, OffloadBatch, TimeRequest, WindowQuery, drop, guarded, of_mission
from comms.session import declare_presence, open_router, watch_presence
from comms.time_master import TimeMaster

from .camera import Camera, Degradation
from .camera.worker import RenderWorker
from .world.geometry import CameraPose

log = logging.getLogger("flight_sim.mission")

POSE_HISTORY = 20_000            # grants of pose history kept per vehicle (about a minute at 0.1 s ticks)
CAMERA_CLEARANCE_M = 0.25        # a camera on a landed vehicle still sits above the ground
PREROLL_HEARTBEAT_S = 0.05       # wall seconds between the vehicles' heartbeats before the clock starts


@dataclass(frozen=True)
class PoseSample:
    t: float
    position: tuple[float, float, float]
    attitude_deg: tuple[float, float, float]     # body roll, pitch, yaw (NED heading)
    gimbal_tilt_deg: float                        # below the horizon, 0..90
    gimbal_pan_deg: float                         # from the nose
    camera_yaw_deg: float                         # the camera's heading (NED)


def pose_of(vehicle, t: float) -> PoseSample:
    (x, y, z), heading, pitch, cam_yaw = vehicle.camera_pose()
    s = vehicle.body.state
    return PoseSample(float(t), (float(x), float(y), float(z)),
                      (math.degrees(s.roll), math.degrees(s.pitch), float(heading)),
                      float(min(90.0, max(0.0, -pitch))), float(vehicle.gimbal.yaw_rel), float(cam_yaw))


def parse_window(parameters: str) -> tuple[float, int, float]:
    """The frames query's ``t0=<s>;n=<frames>;fps=<Hz>`` -> (t0, n, fps) in mission time; ValueError
    naming what is wrong."""
    q = WindowQuery.parse(parameters)
    if q.t0 < 0:
        raise ValueError(f"t0 = {q.t0} is not a mission time (>= 0 s)")
    return q.t0, q.n, q.fps


class MissionHost:
    def __init__(self, sim, config, zenoh_port: int, *, degrade_limited: bool = True, max_step_s: float | None = None,
                 session=None):
        self.sim, self.config = sim, config
        self.keys = Keys(config.mission.name)
        self.n = len(sim.vehicles)
        self.nodes = [uav_node(i) for i in range(self.n)]
        self.base_station = tuple(float(c) for c in sim.world.base_station[:3])
        self.ended = threading.Event()
        self.end_reason = ""
        self._end_lock = threading.Lock()
        self._own_session = session is None
        self._entities = []
        self._poses = [collections.deque(maxlen=POSE_HISTORY) for _ in sim.vehicles]
        self._pose_times = [collections.deque(maxlen=POSE_HISTORY) for _ in sim.vehicles]
        self._record_poses(sim.t)
        # Forked before Zenoh starts its threads: the child gets the world and cameras, nothing else.
        self.renderer = RenderWorker(self._make_cameras(degrade_limited), close_fds=sim.socket_fds(),
                                     warm_up=self._camera_pose(self.pose_at(0, 0.0)))
        try:
            self.session = open_router(zenoh_port) if session is None else session
        except Exception:
            self.renderer.close()
            raise
        # The physics and the MAVLink input are stepped by the master's thread and taken in by the
        # pre-roll and the gate: never two at once.
        self._sim_lock = threading.RLock()
        self.frames_served = 0
        self.failed = False
        self.physics_wall_s = self.render_wall_s = self.render_cpu_s = 0.0
        self.physics_cpu_s = 0.0    # the master thread's own CPU in the steps (below its wall: preempted)
        self.grants = 0
        self.gate_polls = 0         # steps the MAVLink gate held until a vehicle took in what was sent
        try:
            self.shaper = LinkShaper(self.session, self.keys, ChannelModel.from_config(config), self._positions,
                                     nodes=[RC, SIM, *self.nodes])
            self.shaper.attach_local(SIM, lambda d: self._on_control(d.msg), MissionControl)
            self.master = TimeMaster(self.session, self.keys, [RC] + self.nodes, advance_releasing=self._advance,
                                     gate=self._gate, shaper=self.shaper, max_step_s=max_step_s, t0=sim.t,
                                     on_lost=self._on_lost)
            for i in range(self.n):
                self._entities.append(self.session.declare_queryable(self.keys.frames(i), self._frame_handler(i)))
            self._entities.append(self.session.declare_subscriber(
                self.keys.control(), guarded(self._on_control, MissionControl, self.keys.control())))
            self._entities.append(declare_presence(self.session, self.keys.presence(SIM)))
            self._entities.append(watch_presence(self.session, self.keys.all_presence(), self._on_presence))
        except Exception:
            self.close()
            raise

    # -- the world seen by the radio and the cameras ----------------------------------------------------
    def _positions(self, _t: float) -> dict[str, tuple[float, float, float]]:
        # Called while the master is not advancing: the vehicles are where time t has them.
        pos = {RC: self.base_station}
        for node, v in zip(self.nodes, self.sim.vehicles):
            pos[node] = tuple(float(c) for c in v.position())
        return pos

    def _record_poses(self, t: float) -> None:
        for i in range(self.n):
            self._record_pose(i, t)

    def _record_pose(self, i: int, t: float) -> None:
        self._poses[i].append(pose_of(self.sim.vehicles[i], t))
        self._pose_times[i].append(float(t))

    def pose_at(self, i: int, t: float) -> PoseSample:
        """The pose vehicle ``i`` had at mission time ``t`` (the last sample at or before it; samples are
        taken at every grant, so at the start of a sensing window, itself a grant time)."""
        times = self._pose_times[i]
        k = bisect.bisect_right(times, t + 1e-9) - 1
        return self._poses[i][max(k, 0)]

    def _make_cameras(self, degrade_limited: bool) -> list[Camera]:
        limited: tuple[int, ...] = ()
        if degrade_limited:
            from d3arc.decision import limited_detection_robots
            limited = limited_detection_robots(self.config)
        cams = []
        seed = self.config.mission.seed
        for i in range(self.n):
            deg = Degradation.draw(seed * 1000 + i) if i in limited else None
            cams.append(Camera.from_config(self.sim.world, self.config, degradation=deg, seed=seed * 1000 + i))
            if deg is not None:
                log.info("robot %d is limited-detection: its camera is degraded (%s)", i, deg)
        return cams

    # -- camera service -------------------------------------------------------------------------------
    def _camera_pose(self, p: PoseSample) -> CameraPose:
        x, y, z = p.position
        ground = float(self.sim.world.terrain_height(x, y))
        return CameraPose(x, y, max(z, ground + CAMERA_CLEARANCE_M), p.camera_yaw_deg, p.gimbal_tilt_deg)

    def render(self, i: int, t0: float, n: int, fps: float) -> OffloadBatch:
        """Window ``(t0, n, fps)`` of camera ``i``, rendered by the camera worker from the pose at t0."""
        p = self.pose_at(i, t0)
        pose = self._camera_pose(p)
        shots, render_s, render_cpu_s = self.renderer.render(i, pose, t0, n, fps)
        self.render_wall_s += render_s
        self.render_cpu_s += render_cpu_s
        out = [Frame(jpeg=jpeg, sim_time_s=t, position_m=(pose.x, pose.y, pose.z), attitude_deg=p.attitude_deg,
                     gimbal_deg=(p.gimbal_tilt_deg, p.gimbal_pan_deg), fire_share=share)
               for jpeg, t, share in shots]
        return OffloadBatch(robot=i, timestep=0, frames=tuple(out), charged_bytes=0, sent_at_s=float(t0))

    def _frame_handler(self, i: int):
        key = self.keys.frames(i)

        def handle(query) -> None:
            # The agent asks when its window starts and collects the reply when it ends; time
            # may pass meanwhile: the pose comes from the history at t0 and the fire is a function of time.
            try:
                t0, n, fps = parse_window(str(query.parameters))
                batch = self.render(i, t0, n, fps)
                query.reply(key, batch.encode())
                self.frames_served += n
            except Exception as e:
                # Counted and rate-limited as any rejected message: a flood of bad queries is one line.
                drop("bad-window", f"window {str(query.parameters)[:80]!r} refused: {e}", key)
                try:
                    query.reply_err(f"camera {i}: {e}".encode())
                except Exception:
                    pass

        return handle

    # -- the clock ------------------------------------------------------------------------------------
    def _advance(self, t_from: float, t_to: float, woken: list[str], release) -> None:
        w0, c0 = time.perf_counter(), time.thread_time()

        def done(i: int) -> None:
            # Before the agent can ask its camera for a window starting now.
            self._record_pose(i, t_to)
            release(self.nodes[i])

        first = [i for p in woken if (i := uav_index(p)) is not None]
        try:
            with self._sim_lock:
                self.sim.step_until(t_to, order=first, on_vehicle_done=done)
        except Exception:
            # The master's thread ends with this; the mission cannot go on without its physics.
            log.exception("the simulation failed stepping from %.3f s to %.3f s", t_from, t_to)
            self.failed = True
            raise
        self.physics_wall_s += time.perf_counter() - w0
        self.physics_cpu_s += time.thread_time() - c0
        self.grants += 1

    def _gate(self, pid: str, req: TimeRequest) -> bool:
        want = req.notes.get("mavlink_seq")
        i = uav_index(pid)
        if want is None or i is None or i >= self.n:
            return True
        ep = self.sim.endpoints[i]
        if ep.applied_seq >= want:
            return True
        # What the agent sent before asking for time may be in the socket already: take it in at the
        # present mission time, before the step (the master asks again until it is all there).
        with self._sim_lock:
            ep.poll(self.sim.t)
        self.gate_polls += 1
        return ep.applied_seq >= want

    def _on_lost(self, pid: str) -> None:
        log.error("%s vanished: the mission clock goes on without it", pid)

    def _on_presence(self, key: str, alive: bool) -> None:
        # A role started again by hand (an RC after a crash: the agents hold position and wait for it)
        # takes its old place in the lockstep; time does not pass it until it has asked.
        pid = self.keys.node_of(key, "presence")
        if alive and pid in self.master.lost and pid not in self.master.participants and not self.ended.is_set():
            # Said before it rejoins, as its loss was before time went on without it.
            log.warning("%s is back: it rejoins the mission clock at %.3f s", pid, self.master.t)
            self.master.lost.remove(pid)
            self.master.add_participant(pid)

    def _on_control(self, msg: MissionControl) -> None:
        if msg.command != "terminate" or not of_mission(msg, self.keys.mission, self.keys.control()):
            return
        # The end comes both over the radio and on the control key, on two callback threads: the
        # first one ends the mission, once.
        with self._end_lock:
            if self.ended.is_set():
                return
            self.end_reason = msg.reason or ("success" if msg.success else "terminated")
            self.ended.set()
        log.info("the RC ended the mission at %.3f s (%s)", msg.at_s, self.end_reason)

    # -- the whole mission ------------------------------------------------------------------------------
    def preroll(self, should_stop=lambda: False) -> bool:
        """Answer MAVLink at the present mission time until every participant has asked for time;
        False if stopped first."""
        reported = None
        sockets = self.sim.socket_fds()
        while not should_stop():
            waiting = self.master.waiting_for()
            if not waiting:
                return True
            with self._sim_lock:
                # Heartbeats often while the roles connect: an agent's MAVSDK finds its vehicle on the
                # first one, so their gap is that much of its start-up (the keepalive thread's 0.25 s
                # gap is for a clock that is held mid-mission).
                self.sim.keepalive(PREROLL_HEARTBEAT_S)
            if waiting != reported:
                log.info("waiting for %s to join the mission clock", ", ".join(waiting))
                reported = waiting
            # Woken by the next datagram, not a fixed nap: a connecting agent's requests (the streams
            # it stops, one command and its ack at a time) are answered at once rather than one
            # 20 ms nap apart each, which was most of every agent's time from its link to its join.
            try:
                select.select(sockets, [], [], 0.02)
            except (OSError, ValueError):   # a socket closed under us: nap as before
                time.sleep(0.02)
        return False

    def run(self, should_stop=lambda: False, linger_s: float = 3.0) -> float:
        """Pre-roll, then grant time until every participant has left, ``should_stop()``, or ``linger_s``
        wall seconds after the RC ended the mission and left; returns the mission time reached."""
        if not self.preroll(should_stop):
            self.master.stop()
            return self.master.t
        log.info("every participant joined: the mission clock starts at %.3f s", self.master.t)
        wall0 = time.monotonic()
        thread = self.master.start()
        rc_gone_at = None
        while thread.is_alive():
            if should_stop():
                log.info("stopping the mission clock at %.3f s", self.master.t)
                break
            if self.ended.is_set() and RC not in self.master.participants:
                # Nobody hears a robot after the RC has gone: an agent still finishing its task would
                # only make the physics run on. It gets ClockStopped and ends.
                rc_gone_at = rc_gone_at or time.monotonic()
                if time.monotonic() - rc_gone_at > linger_s:
                    log.info("the mission is over; the clock stops for %s",
                             ", ".join(sorted(self.master.participants)) or "nobody")
                    break
            thread.join(0.1)
        self.master.stop()
        wall = time.monotonic() - wall0
        log.info("mission clock stopped at %.3f s after %.1f s wall (%.1fx real time): %d steps, physics %.1f s "
                 "wall (%.1f s CPU), %.1f s wall waiting for requests; %d frames rendered in %.1f s wall (%.1f s CPU); "
                 "MAVLink gate took in input %d times", self.master.t, wall, self.master.t / max(wall, 1e-9),
                 self.grants, self.physics_wall_s, self.physics_cpu_s, self.master.wait_wall_s, self.frames_served,
                 self.render_wall_s, self.render_cpu_s, self.gate_polls)
        log.info("flight-sim: %s", DROPS.totals_line())
        return self.master.t

    def close(self) -> None:
        for e in self._entities:
            try:
                e.undeclare()
            except Exception:
                pass
        self._entities = []
        for part in ("master", "shaper", "renderer"):
            obj = getattr(self, part, None)
            if obj is not None:
                try:
                    obj.close()
                except Exception as e:
                    log.debug("closing %s: %s", part, e)
        if self._own_session:
            try:
                self.session.close()
            except Exception:
                pass
