"""The rc-station process: the RC core on the comms bus, the mission clock and the Full CNN.

What travels (node ``rc``; every robot message reaches it through the shaped radio):
    in   ReadinessReport  topic "state"      robot -> rc   a robot is ready (timestep 0: took off)
    in   OffloadBatch     topic "offload"    robot -> rc   a window for remote detection
    in   Cfa              topic "cfa"        robot -> *    a call-for-aid (the link always delivers it to rc)
    in   MissionControl   topic "control"    operator      "stop" ends the mission
    out  MotionCommand    topic "cmd"        rc -> uav/<i> stage-1 decision (absolute target, heading, tilt)
    out  DetectionResult  topic "detection"  rc -> uav/<i> the Full CNN's result on an offloaded window
    out  Cfa              topic "cfa"        rc -> uav/<i> relay to robots out of the sender's range
    out  MissionControl   topic "control"    rc -> *       "terminate" (with success) when the mission ends;
                                                           also put on d3arc/<m>/control for observers
Presence: the RC holds the liveliness token ``presence/rc`` and watches ``presence/uav/<i>``; a robot
whose token disappears is lost, and the mission ends when every robot is lost.
"""

from __future__ import annotations

import _thread
import logging
import queue
from pathlib import Path
from typing import Callable

import numpy as np

from comms.keys import Keys, uav_index, uav_node
from comms.link import BROADCAST, Delivery
from comms.messages import (DROPS, Cfa, LinkNotice, MissionControl, OffloadBatch, ReadinessReport, RobotOut, drop,
                            guarded, of_mission)
from comms.session import declare_presence, watch_presence
from d3arc.config import Config
from d3arc.decision.rfnn import NETWORKS_DIR
from d3arc.metrics import summarise, window_fire_share, write_summary

from .core import Outputs, RcCore, remote_scs
from .mission_log import MissionLog

log = logging.getLogger("rc_station")

# Mission-clock seconds between the RC's checks for lost robots while nothing arrives.
POLL_S = 1.0
# Mission-clock seconds the RC stays in the lockstep after the end, for its last messages to go out.
FLUSH_S = 1e-3


def decode_frames(batch: OffloadBatch) -> tuple[list[np.ndarray], float | None]:
    """The window's frames as BGR images, and the largest ground-truth fire share among them."""
    import cv2

    frames = []
    for f in batch.frames:
        img = cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if img is not None:
            frames.append(img)
    return frames, window_fire_share(batch.frames)


class RcStation:
    """One mission of the RC. ``clock`` is a comms Clock with a radio and an inbox for node ``rc``."""

    def __init__(self, config: Config, clock, session, out_dir: str | Path | None, models_dir: str | Path = NETWORKS_DIR,
                 detector=None, detector_loader: Callable[[], object] | None = None, policy=None,
                 interrupt_main_on_stop: bool = False):
        self.config, self.clock, self.session = config, clock, session
        self.keys = Keys(config.mission.name)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.mission_log = MissionLog(self.out_dir / "mission.jsonl" if self.out_dir else None)
        self.core = RcCore(config, self.mission_log, models_dir, policy=policy, t_start=clock.now())
        self.detector = detector
        self._detector_loader = detector_loader
        self._lost: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._token = self._presence_sub = self._control_sub = None
        self._stop_requested = False
        # In the rc-station command the loop runs on the main thread, where a stop must also get through
        # a clock wait that may never return (a time master that died without a last grant).
        self._interrupt_main = interrupt_main_on_stop
        self.summary: dict | None = None

    # -------------------------------------------------------------------------------- presence
    def _start_presence(self) -> None:
        if self.session is None:
            return
        # A LockstepClock holds this token already; on the wall clock nobody else does.
        self._token = declare_presence(self.session, self.keys.presence("rc"))

        def on_presence(key: str, alive: bool) -> None:
            robot = uav_index(self.keys.node_of(key, "presence"))
            if robot is None:
                return
            if not alive:
                self._lost.put(robot)

        self._presence_sub = watch_presence(self.session, self.keys.all_presence(), on_presence)

        def on_control(msg: MissionControl) -> None:
            # An operator's stop (d3arc run on Ctrl-C) may come straight over Zenoh rather than the radio.
            if msg.command == "stop" and of_mission(msg, self.keys.mission, self.keys.control()):
                self._stop_requested = True
                if self._interrupt_main and not self.core.ended:
                    _thread.interrupt_main()

        self._control_sub = self.session.declare_subscriber(
            self.keys.control(), guarded(on_control, MissionControl, self.keys.control()))

    # -------------------------------------------------------------------------------- the loop
    def run(self) -> dict:
        """Serve the mission until it ends; returns the summary (also written to summary.json).

        The mission log and summary are written however the loop ends: a stopped clock or an interrupt
        ends the mission as "stopped" at the last mission time, with every record up to it.
        """
        from comms.clock import ClockStopped

        self._start_presence()
        try:
            while not self.core.ended:
                now = self.clock.now()
                wait = min(POLL_S, self.core.deadline() - now)
                delivery = self.clock.wait_for(None, max(0.0, wait))
                if delivery is not None:
                    self._handle(delivery)
                # The stop first: the agents leave on the same stop, and their presence going away
                # may reach this loop in the same wait; the mission ended because it was stopped.
                if self._stop_requested and not self.core.ended:
                    self.core.end(self.clock.now(), "stopped")
                    self._announce_end()
                if not self.core.ended:
                    self._drain_lost()
                if not self.core.ended:     # (a lost robot may have been the last one)
                    self._execute(self.core.on_time(self.clock.now()))
            # One more clock call before the caller leaves the lockstep: it tells the time master how many
            # envelopes the RC has sent, so the terminate is delivered before time moves on (a leave alone
            # does not make the master wait for them).
            self.clock.sleep(FLUSH_S)
        except ClockStopped:
            log.warning("the mission clock stopped at %.3f s; ending the mission", self.clock.now())
        finally:
            if not self.core.ended:
                self.core.end(self.clock.now(), "stopped")
                self._announce_end()
            self.mission_log.close()
            # What this process dropped goes into the summary, not the mission log: a flood of hostile
            # messages leaves mission.jsonl as it would have been.
            extra = {"dropped_messages": DROPS.snapshot()}
            self.summary = (write_summary(self.mission_log.records, self.out_dir / "summary.json", extra)
                            if self.out_dir is not None else {**summarise(self.mission_log.records), **extra})
            log.info("rc-station: %s", DROPS.totals_line())
        return self.summary

    def _drain_lost(self) -> None:
        while True:
            try:
                robot = self._lost.get_nowait()
            except queue.Empty:
                return
            self._execute(self.core.on_robot_lost(robot, self.clock.now()))

    def _time_of(self, d: Delivery) -> float:
        return d.delivered_at_s if d.delivered_at_s > 0 else self.clock.now()

    def _handle(self, d: Delivery) -> None:
        t = self._time_of(d)
        msg = d.msg
        robot = getattr(msg, "sender" if isinstance(msg, Cfa) else "robot", None)
        if robot is not None and robot not in self.core.tracks:
            drop("unknown-robot", f"{type(msg).__name__} of robot {robot} from {d.src[:40]}",
                 self.keys.radio_rx("rc"))
            return
        if isinstance(msg, MissionControl) and not of_mission(msg, self.keys.mission, self.keys.radio_rx("rc")):
            return
        if isinstance(msg, ReadinessReport):
            self._execute(self.core.on_report(msg, t))
        elif isinstance(msg, OffloadBatch):
            frames, share = decode_frames(msg)
            try:
                conf, scs = remote_scs(self._get_detector(), frames)
            except ValueError as exc:
                # A window the CNN cannot take (frames of no size, say) must not take the RC down; the robot
                # still gets an answer, with no evidence in it.
                log.error("robot %d's window of timestep %d could not be processed: %s", msg.robot, msg.timestep, exc)
                conf, scs = [], 0.0
            self._execute(self.core.on_remote_detection(msg.robot, msg.timestep, conf, scs, t, share))
        elif isinstance(msg, Cfa):
            self._execute(self.core.on_cfa(msg, t))
        elif isinstance(msg, RobotOut):
            log.warning("robot %d is out of the mission at %.2f s: %s", msg.robot, t, msg.reason)
            self._execute(self.core.on_robot_lost(msg.robot, t, msg.reason))
        elif isinstance(msg, LinkNotice):
            self.mission_log({"type": "link_notice", "t": t, "dest": msg.dest, "topic": msg.topic,
                              "reason": msg.reason})
        elif isinstance(msg, MissionControl) and msg.command == "stop":
            self.core.end(t, "stopped")
            self._announce_end()

    def _get_detector(self):
        if self.detector is None:
            self.detector = self._detector_loader() if self._detector_loader else _load_full_cnn()
        return self.detector

    def _execute(self, out: Outputs) -> None:
        for cmd in out.commands:
            self.clock.send(uav_node(cmd.robot), "cmd", cmd)
        for det in out.detections:
            self.clock.send(uav_node(det.robot), "detection", det)
        for robot, cfa in out.relays:
            self.clock.send(uav_node(robot), "cfa", cfa)
        if out.ended:
            self._announce_end()

    def _announce_end(self) -> None:
        c = self.core
        msg = MissionControl(command="terminate", mission=self.config.mission.name, reason=c.end_reason,
                             at_s=float(self.clock.now()), success=c.success)
        self.clock.send(BROADCAST, "control", msg)
        if self.session is not None:
            self.session.put(self.keys.control(), msg.encode())

    def close(self) -> None:
        for entity in (self._control_sub, self._presence_sub, self._token):
            if entity is not None:
                entity.undeclare()


def _load_full_cnn():
    import detectors

    return detectors.load("full")

