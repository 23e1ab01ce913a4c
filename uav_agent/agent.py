"""The robot of the paper as one process: take off, report ready, then the robot loop until the mission ends.

Per task (one motion command of the RC, or one step of its own while it answers a call-for-aid):
    motion command -> 360-degree obstacle check -> fly it, movement time measured on the mission clock
    -> stage-2 decision (offload, or which onboard CNN) from this timestep's CPU frequency and link rate
    -> sense for s (33 frames; s / fv_CFA in a CFA) -> detect onboard (T_computation charged on the
    clock) or offload over the shaped link (T_transmission, the RC's full-CNN result)
    -> SCS (capped for a limited-detection robot) -> CFA broadcast if it is the best so far in
    [eta_cfa, eta_min) -> readiness report with the state (and, for evaluation, the window's ground-truth
    fire share, so that the RC can tell a false positive on an onboard window too).

Everything the agent waits for, it waits for on the mission clock (lockstep in simulation), so that
time passes for the others while it flies and senses, and never passes while it computes.

Wires (node ``uav/<i>``), as rc_station/station.py reads them:
    out  ReadinessReport  topic "state"    -> rc      shaped uplink
    out  OffloadBatch     topic "offload"  -> rc      shaped uplink, charged 33 x 519 KB by default
    out  Cfa              topic "cfa"      -> *       broadcast within delta_CFA (and always the RC)
    in   MotionCommand    topic "cmd", DetectionResult "detection", Cfa "cfa" (relays), MissionControl
    presence             liveliness token presence/uav/<i>; the RC's presence/rc is watched
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import threading
from dataclasses import dataclass, field

from comms.keys import RC, Keys, uav_node
from comms.link import BROADCAST, Delivery
from comms.messages import (Cfa, DetectionResult, LinkNotice, MissionControl, MotionCommand, OffloadBatch,
                            ReadinessReport, RobotOut, DROPS, guarded, of_mission)
from comms.session import declare_presence, present, watch_presence
from d3arc.config import Config
from d3arc.decision import (ROBOT_ACTIONS, Bounds, CfaCall, CfaTracker, RobotAction, cfa_move, detection_times,
                            draw_resources, limited_detection_robots, mechanisms, reached, robot_policy,
                            robot_state, should_join, stream, window_frames)
from d3arc.decision.policies import detection_choice
from d3arc.decision.rfnn import NETWORKS_DIR
from d3arc.decision.rng import link_rate_bps
from d3arc.decision.timing import sensing_period_s
from d3arc.metrics import window_fire_share
from d3arc.priority import run_in_background

from .geo import LocalFrame
from .motion import Vehicle, fly, movement_time_limit_s
from .sensing import Camera, Detection, OnboardDetectors

log = logging.getLogger("uav_agent")

POLL_S = 1.0              # mission seconds between looks at presence and mission state while waiting
RC_QUERY_WALL_S = 5.0     # wall seconds to ask whether the RC is there at start
OFFLOAD_RESULT_S = 600.0  # mission seconds an offloaded window may take before the agent gives up on it
LEAVE_FLUSH_S = 1e-3      # mission seconds a leaving robot waits for its RobotOut to be on its way
MAX_REASON_CHARS = 400    # of a leaving robot's words to the RC


@dataclass
class Task:
    """One unit of the robot loop: where to go, and whether it is the robot's own CFA step."""

    timestep: int
    target_enu: tuple[float, float, float]
    yaw_deg: float
    tilt_deg: float
    in_cfa: bool = False
    speed_factor: float = 1.0
    eta_prev: float | None = None         # the RC's eta_{k-1} and T(k-1), from the command (None: unknown)
    timestep_prev_s: float | None = None


@dataclass
class Progress:
    """What the robot carries from one task to the next."""

    last_task: int = 0
    scs_prev: float = 0.0
    elapsed_prev_s: float = 0.0
    tasks: int = 0
    suppressed_moves: int = 0
    offloads: int = 0
    onboard: int = 0
    cfa_sent: int = 0
    cfa_joined: int = 0
    heard_cfa: set = field(default_factory=set)


def previous_step(task: Task, progress: Progress) -> tuple[float, float, bool]:
    """(eta_{k-1}, T(k-1)) for the robot state of ``task``, and whether they are the RC's.

    The paper's eta_{k-1} is the cooperative SCS and T(k-1) the duration of the RC's previous timestep,
    which only the RC knows. A command without them (an older or scripted RC) and the robot's own CFA
    steps (no command at all) leave the robot with its own last SCS and task time.
    """
    if task.eta_prev is not None and task.timestep_prev_s is not None:
        return float(task.eta_prev), float(task.timestep_prev_s), True
    return progress.scs_prev, progress.elapsed_prev_s, False


class Agent:
    """One UAV agent. ``clock`` is a comms clock with radio and inbox (LockstepClock or WallClock), the
    one ``vehicle`` was made with."""

    def __init__(self, config: Config, robot: int, vehicle: Vehicle, clock, session, camera: Camera, *,
                 rc_position_m: tuple[float, float, float] | None = None, models_dir: str = str(NETWORKS_DIR),
                 detectors: OnboardDetectors | None = None, world_origin=None, lockstep: bool = True):
        if clock is not vehicle.raw_clock:
            raise ValueError("the agent and its vehicle must share one mission clock")
        # The vehicle's view of the clock: every wait carries the mavlink_seq note.
        self.config, self.robot, self.vehicle, self.clock, self.session = config, robot, vehicle, vehicle.clock, session
        self.camera = camera
        self.lockstep = lockstep
        self.keys = Keys(config.mission.name)
        self.node = uav_node(robot)
        self.mech = mechanisms(config.mission.strategy)
        self.policy = robot_policy(config.mission.strategy, config, models_dir)
        self.limited = robot in limited_detection_robots(config)
        self.detectors = detectors or onboard_detectors(config, robot)
        self.bounds = Bounds.world(config)  # replaced at take-off, once home is known
        self.cfa_tracker = CfaTracker(config)
        self.cfa_call: CfaCall | None = None
        # Calls for aid as they arrive (on Zenoh's thread), decided on by the agent's own thread.
        self._heard_calls: list[Cfa] = []
        self._calls_lock = threading.Lock()
        self.cfa_step = 0
        self.progress = Progress()
        self.rc_position_m = rc_position_m
        self.world_origin = world_origin
        self.frame: LocalFrame | None = None
        self.rc_present = threading.Event()
        self._rc_was_gone = False   # set when the RC's token vanished: a returning RC hears our last report
        self._last_command = b""   # the last RC command flown, encoded (NaN fields compare equal so)
        self.ended = threading.Event()
        self._end_lock = threading.Lock()
        self.end_reason = ""
        self._last_report: ReadinessReport | None = None
        self._warned_no_rc_prev = False
        self._token = self._rc_watch = self._control_sub = None
        # The onboard CNN's worker (one window at a time): see _run_task.
        # The CNN only has to be done once its modelled computation time has passed: in the background
        # (d3arc.priority), so that it never delays this or another role's lockstep step.
        self._cnn = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="onboard-cnn",
                                                          initializer=run_in_background)

    # ------------------------------------------------------------------------------ presence & control
    def _start_presence(self) -> None:
        if not self.lockstep:
            # The lockstep clock holds this node's token itself (the time master watches it).
            self._token = declare_presence(self.session, self.keys.presence(self.node))
        rc_key = self.keys.presence(RC)

        def on_presence(key: str, alive: bool) -> None:
            if key != rc_key:
                return
            if alive:
                if not self.rc_present.is_set():
                    log.info("the RC is %s", "back" if self._rc_was_gone else "here")
                self.rc_present.set()
            elif self.rc_present.is_set():
                if not self.ended.is_set():    # at the mission's end the RC leaves, as it should
                    log.warning("the RC is gone: holding position until it comes back")
                self._rc_was_gone = True
                self.rc_present.clear()

        self._rc_watch = watch_presence(self.session, rc_key, on_presence)
        if self.lockstep:
            # The mission clock started only once every participant, the RC included, had joined it:
            # the RC is there. Asking Zenoh instead would make the start depend on when its answer
            # comes, on the wall clock (a late one once made an agent repeat its first report, and the
            # RC's repeated command then flew as a second task).
            self.rc_present.set()
        elif present(self.session, rc_key, timeout_s=RC_QUERY_WALL_S):
            self.rc_present.set()
        control = self.keys.control()
        self._control_sub = self.session.declare_subscriber(
            control, guarded(lambda msg: self._on_control(msg, control), MissionControl, control))
        radio = self.keys.radio_rx(self.node)
        self.clock.on(MissionControl, lambda d: self._on_control(d.msg, radio))

    def _on_control(self, msg: MissionControl, origin: str = "") -> None:
        if not of_mission(msg, self.keys.mission, origin):
            return
        # The same end comes by radio and on the control key, on two Zenoh threads.
        with self._end_lock:
            if msg.command not in ("terminate", "stop") or self.ended.is_set():
                return
            self.end_reason = f"{msg.command} ({'success' if msg.success else msg.reason or 'no success'})"
            self.ended.set()
        log.info("mission ended by the RC: %s", self.end_reason)

    def leave(self, reason: str) -> None:
        """Tell the RC that this robot leaves the mission and why (``RobotOut``, over the radio), and
        let one instant of mission time pass so that the clock delivers it before this participant
        goes (a leave alone does not make the time master wait for what was sent)."""
        try:
            self.clock.send(RC, "out", RobotOut(self.robot, reason[:MAX_REASON_CHARS], self.clock.now()))
            self.clock.sleep(LEAVE_FLUSH_S)
        except Exception as exc:   # the radio or the clock may be what failed
            log.warning("could not tell the RC why robot %d leaves: %s", self.robot, exc)

    def close(self) -> None:
        # The agent's end-of-mission word on what it refused (the RC's summary has only the RC's).
        log.info("robot %d: %s", self.robot, DROPS.totals_line())
        self._cnn.shutdown(wait=False, cancel_futures=True)
        for entity in (self._control_sub, self._rc_watch, self._token):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:  # a session already closed has released them
                    pass

    # ------------------------------------------------------------------------------ start-up
    def start(self, same_clock: bool) -> None:
        """Connect, wait for health, arm, take off to the mission altitude (the link is connected already)."""
        v, link = self.vehicle, self.vehicle.link
        v.call(link.wait_healthy(), None)
        v.call(link.arm(), None)
        v.calibrate(same_clock)
        # Take-off is the autopilot's own manoeuvre: the agent sits in the mission clock meanwhile.
        v.call(link.takeoff(self.config.mission.altitude_m))
        # Takes gimbal control and learns which gimbal command the vehicle takes, before the mission.
        v.call(link.set_gimbal(0.0))
        home = link.home
        if home is None:
            raise RuntimeError("the autopilot never sent HOME_POSITION: cannot place the vehicle in the world")
        self.frame = LocalFrame.from_home(home, self.world_origin) if self.world_origin else LocalFrame.from_home(home)
        # The robot has no terrain map: its own moves (CFA) stay at least half the take-off altitude
        # above its home, as the RC's stay above its geofence floor; LiDAR guards the rest.
        self.bounds = Bounds.world(self.config, floor_m=self.frame.home_enu[2] + 0.5 * self.config.mission.altitude_m)
        if self.rc_position_m is None:
            self.rc_position_m = self.frame.home_enu
            log.warning("no --rc-position: the RC is taken to be at this robot's home %s", self.rc_position_m)
        log.info("robot %d took off to %.1f m; home at world %s; %s-detection", self.robot,
                 self.config.mission.altitude_m, tuple(round(c, 2) for c in self.frame.home_enu),
                 "limited" if self.limited else "standard")

    # ------------------------------------------------------------------------------ the loop
    def run(self) -> str:
        """The whole life of the agent after take-off; returns why it ended."""
        self._start_presence()
        self.clock.on(Cfa, self._on_cfa)
        self._report(self._ready_report(0, decision="", scs=0.0))
        while not self.ended.is_set():
            self._wait_for_rc()
            if self.ended.is_set():
                break
            task = self._next_task()
            if task is None or self.ended.is_set():
                continue
            self._run_task(task)
        self.vehicle.call(self.vehicle.link.hold())
        return self.end_reason or "ended"

    def _wait_for_rc(self) -> None:
        if self.rc_present.is_set():
            return
        self.vehicle.call(self.vehicle.link.hold())
        while not self.rc_present.is_set() and not self.ended.is_set():
            self.clock.sleep(POLL_S)
        if self._rc_was_gone and self._last_report is not None and not self.ended.is_set():
            # A restarted RC knows nothing of us: say again where we are and that we are ready.
            self._rc_was_gone = False
            self._report(self._last_report)

    def _next_task(self) -> Task | None:
        self._take_calls()
        if self.cfa_call is not None:
            return self._cfa_task()
        d = self.clock.wait_for(lambda d: isinstance(d.msg, MotionCommand) and d.msg.robot == self.robot, POLL_S)
        self._take_calls()
        if d is None:
            return None
        log.debug("command %d from %s (seq %d, delivered at %.3f s)", d.msg.timestep, d.src, d.seq, d.delivered_at_s)
        if self.cfa_call is not None:
            log.info("command for timestep %d dropped: this robot is answering a call for aid", d.msg.timestep)
            return self._cfa_task()
        encoded = d.msg.encode()
        if encoded == self._last_command:
            # The RC answers a repeated report with its last command, in case the first was lost; this
            # one was not: flying it again would be a task of its own.
            log.info("command for timestep %d again: flown already", d.msg.timestep)
            return None
        self._last_command = encoded
        return self._task_of(d.msg)

    def _task_of(self, cmd: MotionCommand) -> Task:
        now = self.vehicle.sample()
        here = self.frame.to_world(*now.position)
        target = tuple(h + o for h, o in zip(here, cmd.position_m)) if cmd.position_is_offset else cmd.position_m
        yaw_now = now.yaw_deg if math.isfinite(now.yaw_deg) else 0.0
        yaw = yaw_now + cmd.yaw_deg if cmd.yaw_is_offset else cmd.yaw_deg
        # Task ids must grow per robot (the RC drops a report whose id it has seen): after the robot's
        # own CFA steps, an RC timestep may not have caught up with them.
        k = max(cmd.timestep, self.progress.last_task + 1)
        return Task(k, tuple(float(v) for v in target), float(yaw), float(cmd.gimbal_tilt_deg),
                    speed_factor=float(cmd.speed_factor or 1.0), eta_prev=cmd.eta_prev,
                    timestep_prev_s=cmd.timestep_prev_s)

    def _cfa_task(self) -> Task:
        now = self.vehicle.sample()
        here = self.frame.to_world(*now.position)
        yaw = now.yaw_deg if math.isfinite(now.yaw_deg) else 0.0
        tilt = now.gimbal_tilt_deg if math.isfinite(now.gimbal_tilt_deg) else 0.0
        self.cfa_step += 1
        i, cands = cfa_move(self.config, self.robot, self.cfa_step, here, yaw, tilt, self.cfa_call, self.bounds)
        return Task(self.progress.last_task + 1, tuple(float(v) for v in cands.targets[i]),
                    float(cands.headings_deg[i]), float(cands.actions[i][4]), in_cfa=True,
                    speed_factor=self.config.d3arc.cfa_factor)

    # ------------------------------------------------------------------------------ one task
    def _run_task(self, task: Task) -> None:
        cfg = self.config
        t_start = self.clock.now()
        self.clock.radio.timestep = task.timestep
        move = self._move(task)
        if self.ended.is_set():
            return  # the mission ended while the robot flew: no window to sense, nobody to report to
        here = self.frame.to_world(*move.final.position)
        yaw = move.final.yaw_deg if math.isfinite(move.final.yaw_deg) else task.yaw_deg
        tilt = move.final.gimbal_tilt_deg if math.isfinite(move.final.gimbal_tilt_deg) else task.tilt_deg

        # Stage 2 (@robot), after the motion and before sensing.
        res = draw_resources(cfg, self.robot, task.timestep)
        distance = math.dist(here, self.rc_position_m)
        rate = link_rate_bps(cfg, distance, res)
        eta_prev, timestep_prev_s, from_rc = previous_step(task, self.progress)
        if not from_rc and not task.in_cfa and not self._warned_no_rc_prev:
            # Once: every later command from the same RC would say the same.
            log.warning("command %d carries no eta_{k-1} / T(k-1): the robot state uses this robot's own "
                        "last SCS and task time instead", task.timestep)
            self._warned_no_rc_prev = True
        state = robot_state(cfg, res, yaw, tilt, distance, rate, eta_prev, timestep_prev_s)
        choice = detection_choice(self.policy, state,
                                  stream(cfg.mission.seed, "robot_choice", self.robot, task.timestep))
        action = ROBOT_ACTIONS[choice.index]

        # Sense for s (s / fv_CFA in a CFA): the window is what the camera saw over that period.
        n = window_frames(cfg, task.in_cfa)
        s = sensing_period_s(cfg, task.in_cfa)
        t_sense = self.clock.now()
        window = self.camera.request(t_sense, n, cfg.sensing.camera_fps)
        self.clock.sleep_until(t_sense + s, stop=self.ended.is_set)
        if self.ended.is_set():
            return
        frames = window.frames()

        computation_s = transmission_s = 0.0
        decision = "offload" if action.offload else action.model
        result = self._offload(task, frames) if action.offload else None
        if result is not None:
            transmission_s, detection = result
            self.progress.offloads += 1
        else:
            if action.offload:
                # No path to the RC (or no answer): the window is still worth a confidence.
                action = RobotAction(offload=False, model="quantized")
                decision = action.model
                log.warning("offload of timestep %d failed: detecting on board (%s) instead", task.timestep,
                            action.model)
            computation_s, _ = detection_times(cfg, action, res, rate, task.in_cfa)
            # The CNN runs at this machine's speed while the robot is charged its modelled time: it
            # runs on a worker while that time passes, and its answer is taken once it has passed.
            running = self._cnn.submit(self.detectors.detect, action.model, frames)
            self.clock.sleep(computation_s, stop=self.ended.is_set)
            detection = running.result()
            self.progress.onboard += 1
        if self.ended.is_set():
            return  # nobody is left to read the report

        scs = detection.scs
        if self.mech.cfa and self.cfa_tracker.observe(scs):
            self._call_for_aid(task.timestep, here, yaw, scs)
        self._take_calls()
        if task.in_cfa and reached(here, self.cfa_call, cfg.d3arc.region_size_m):
            log.info("reached the region of robot %d's call: leaving the CFA", self.cfa_call.sender)
            self.cfa_call = None
        elapsed = self.clock.now() - t_start
        # The estimate of the action executed, which is the chosen one unless a failed offload fell back
        # on board (the one pass scored all three).
        estimate = choice.estimate_of(ROBOT_ACTIONS.index(action))
        report = self._ready_report(task.timestep, decision=decision, scs=scs, sample=move.final, res=res,
                                    distance=distance, rate=rate, motion_s=move.motion_s, sensing_s=s,
                                    computation_s=computation_s, transmission_s=transmission_s,
                                    in_cfa=self.cfa_call is not None, prev=(eta_prev, timestep_prev_s),
                                    fire_share_max=window_fire_share(frames), estimate=estimate)
        self._report(report)
        p = self.progress
        p.last_task, p.scs_prev, p.elapsed_prev_s = task.timestep, scs, elapsed
        p.tasks += 1
        p.suppressed_moves += int(bool(move.suppressions))
        log.info("task %d%s: moved %.1f m in %.2f s%s, %s, SCS %.3f%s, ready at %.2f s", task.timestep,
                 " (CFA)" if task.in_cfa else "", math.dist((0, 0, 0), move.allowed_ned), move.motion_s,
                 f" ({move.suppressed_m:.1f} m suppressed by obstacles)" if move.suppressions else "",
                 decision, scs, " (capped)" if detection.capped else "", self.clock.now())

    def _move(self, task: Task):
        cfg, v = self.config, self.vehicle
        goal_ned = self.frame.to_local(*task.target_enu)
        now = v.sample()
        horizontal = math.hypot(goal_ned[0] - now.north_m, goal_ned[1] - now.east_m)
        vertical = goal_ned[2] - now.down_m
        speed = cfg.physical.speed_m_s * task.speed_factor
        if task.speed_factor != 1.0:
            v.call(v.link.set_speed_factor(task.speed_factor))
        limit = movement_time_limit_s(horizontal, speed, vertical, cfg.physical.vertical_speed_m_s * task.speed_factor,
                                      (task.yaw_deg - (now.yaw_deg if math.isfinite(now.yaw_deg) else 0.0)))
        try:
            return fly(v, goal_ned, task.yaw_deg, task.tilt_deg, safety_distance_m=cfg.sensing.safety_distance_m,
                       time_limit_s=limit, sector_half_fov_deg=180.0 / cfg.sensing.lidar_count,
                       stop=self.ended.is_set)
        finally:
            if task.speed_factor != 1.0:
                v.call(v.link.set_speed_factor(1.0))

    def _offload(self, task: Task, frames) -> tuple[float, object] | None:
        """Send the window to the RC and wait for its full-CNN result; (transmission s, Detection)."""
        cfg = self.config
        charged = 0 if cfg.sensing.charge_encoded_size else len(frames) * cfg.sensing.frame_size_bytes
        t_sent = self.clock.now()
        batch = OffloadBatch(robot=self.robot, timestep=task.timestep, frames=tuple(frames), charged_bytes=charged,
                             sent_at_s=t_sent)
        seq = self.clock.send(RC, "offload", batch, charged_bytes=charged, timestep=task.timestep)

        def answer(d: Delivery) -> bool:
            m = d.msg
            return ((isinstance(m, DetectionResult) and m.robot == self.robot and m.timestep == task.timestep)
                    or (isinstance(m, LinkNotice) and m.seq == seq))

        d = self.clock.wait_for(answer, OFFLOAD_RESULT_S, stop=self.ended.is_set)
        if d is None or isinstance(d.msg, LinkNotice):
            log.warning("offload of timestep %d: %s", task.timestep,
                        d.msg.reason if d is not None else f"no result within {OFFLOAD_RESULT_S:.0f} s")
            return None
        result: DetectionResult = d.msg
        # The RC's processing time is negligible (paper): from sending to its answer is the transmission.
        transmission_s = self.clock.now() - t_sent
        # The RC applies the limited-detection cap to the windows it processes.
        return transmission_s, Detection(result.model, tuple(result.confidences), float(result.scs))

    def _call_for_aid(self, timestep: int, here, yaw: float, scs: float) -> None:
        msg = Cfa(sender=self.robot, timestep=timestep, position_m=tuple(float(c) for c in here), yaw_deg=float(yaw),
                  confidence=float(scs), sent_at_s=self.clock.now())
        self.clock.send(BROADCAST, "cfa", msg, timestep=timestep)
        self.progress.cfa_sent += 1
        log.info("call for aid: SCS %.3f at %s", scs, tuple(round(c, 1) for c in here))

    def _on_cfa(self, d: Delivery) -> None:
        """A CFA broadcast or relay (on Zenoh's thread, while the agent is in a clock call): kept for
        ``_take_calls``. Deciding here would place the robot by whichever telemetry sample MAVSDK had
        handed over at that wall-clock moment."""
        with self._calls_lock:
            self._heard_calls.append(d.msg)

    def _take_calls(self) -> None:
        """Join or not each call for aid heard since the last look, from the robot's position now (the
        sample stamped at the current mission time)."""
        with self._calls_lock:
            calls, self._heard_calls = self._heard_calls, []
        here = None
        for call in calls:
            key = (call.sender, call.timestep)
            if not self.mech.cfa or key in self.progress.heard_cfa or call.sender == self.robot or self.frame is None:
                continue
            self.progress.heard_cfa.add(key)
            if here is None:
                here = self.frame.to_world(*self.vehicle.sample().position)
            self._consider_call(call, here)

    def _consider_call(self, call: Cfa, here) -> None:
        c = CfaCall(call.sender, tuple(call.position_m), call.yaw_deg, call.confidence, call.timestep)
        speed = self.config.physical.speed_m_s * self.config.d3arc.cfa_factor
        if should_join(self.robot, here, c, speed, self.config.d3arc.cfa_max_travel_s, self.cfa_call):
            log.info("joining robot %d's call for aid (SCS %.3f, %.0f m away)", call.sender, call.confidence,
                     math.dist(here, call.position_m))
            self.cfa_call = c
            self.cfa_step = 0
            self.progress.cfa_joined += 1

    # ------------------------------------------------------------------------------ reports
    def _ready_report(self, timestep: int, *, decision: str, scs: float, sample=None, res=None, distance=None,
                      rate=0.0, motion_s=0.0, sensing_s=0.0, computation_s=0.0, transmission_s=0.0,
                      in_cfa=False, prev: tuple[float, float] | None = None,
                      fire_share_max: float | None = None, estimate: float | None = None) -> ReadinessReport:
        s = sample or self.vehicle.sample()
        here = self.frame.to_world(*s.position)
        res = res or draw_resources(self.config, self.robot, timestep)
        distance = math.dist(here, self.rc_position_m) if distance is None else distance
        if timestep == 0:
            rate = link_rate_bps(self.config, distance, res)
        # The report carries the state the robot decided with, so that warm-up samples rebuild it.
        prev_scs, prev_elapsed_s = prev if prev is not None else (self.progress.scs_prev, self.progress.elapsed_prev_s)
        return ReadinessReport(
            robot=self.robot, timestep=timestep, position_m=tuple(float(c) for c in here),
            yaw_deg=float(s.yaw_deg if math.isfinite(s.yaw_deg) else 0.0),
            gimbal_tilt_deg=float(s.gimbal_tilt_deg if math.isfinite(s.gimbal_tilt_deg) else 0.0),
            cpu_freq_ratio=res.cpu_freq_ratio(self.config), distance_to_rc_m=float(distance),
            bandwidth_hz=res.bandwidth_hz, rate_bps=float(rate), prev_scs=float(prev_scs),
            prev_elapsed_s=float(prev_elapsed_s), decision=decision, scs=float(scs),
            motion_s=float(motion_s), sensing_s=float(sensing_s), computation_s=float(computation_s),
            transmission_s=float(transmission_s), ready_at_s=self.clock.now(), in_cfa=bool(in_cfa),
            fire_share_max=fire_share_max, estimate=estimate)

    def _report(self, report: ReadinessReport) -> None:
        self.clock.send(RC, "state", report, timestep=report.timestep)
        self._last_report = report


def onboard_detectors(config: Config, robot: int) -> OnboardDetectors:
    """Both onboard CNNs, loaded now, with this robot's limited-detection cap: missing weights are a
    start-up error (FileNotFoundError naming the file), not a surprise at the first window."""
    limited = robot in limited_detection_robots(config)
    detectors = OnboardDetectors(config.mission.limited_detection_cap if limited else None)
    for kind in ("full", "quantized"):
        detectors.model(kind)
    return detectors
