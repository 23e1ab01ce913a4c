"""Telemetry: what the vehicle's messages say, kept for the agent, and the waits for the next of it.

:class:`TelemetryFeed` holds the state the autopilot reports (heartbeat, attitude, health, GPS fix,
home, gimbal, status text), every LOCAL_POSITION_NED as a stamped :class:`Telemetry` sample, and the
range sensors' newest readings. Its ``on_<message>`` handlers run on the link's event loop, one
message at a time as the link dispatches them; the agent's thread may read samples and ranges at any
time (``sample_stamped``, ``ranges_stamped``), hence the two locks.

Samples are looked up by their ``time_boot_ms`` stamp, in stamp order, never as "whatever arrived
last": in lockstep the agent must act on telemetry stamped at the current simulated time.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
import time
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as mavlink

from d3arc.angles import wrap_deg, wrap_deg_exact

from . import ranges as ranges_mod
from .types import AutopilotTimeout, ObstacleRanges, RangeReading, Telemetry

if TYPE_CHECKING:
    from .link import AutopilotLink

log = logging.getLogger("uav_agent.autopilot")

HISTORY = 4096             # telemetry samples kept: at 50 Hz that is over a minute of simulated time
OBSTACLE_PENDING_MAX = 16  # OBSTACLE_DISTANCE messages with slots of their own kept unread, at most
STATUS_TEXTS = 20          # STATUSTEXT lines kept
STATUS_RECENT_MS = 1000    # without a mark, an error quotes what the autopilot said this long before its last message


def yaw_error_deg(a_deg: float, b_deg: float) -> float:
    """How far apart two headings are, degrees in [0, 180]."""
    return abs(wrap_deg(a_deg - b_deg))


class Next:
    """"The next one" (message, sample, range readings) for the loop's waiters: :meth:`event` is what a
    waiter starting now waits on, :meth:`fire` wakes those of the present one, and a wait started after
    it waits for the next. An event is made only when someone waits: a new one per message, and another
    per range reading, took 1-2 us of each message's 2-7 us dispatch. Loop thread only."""

    __slots__ = ("_event",)

    def __init__(self):
        self._event: asyncio.Event | None = None

    def event(self) -> asyncio.Event:
        if self._event is None:
            self._event = asyncio.Event()
        return self._event

    def fire(self) -> None:
        event, self._event = self._event, None
        if event is not None:
            event.set()


class TelemetryFeed:
    """One vehicle's telemetry, fed by the link's dispatch (:meth:`handlers`).

    ``link`` gives the system id for messages; ``waiting`` is the context a wait for the vehicle's next
    sample runs in (the link counts such waits for a lockstep caller, ``lockstep.py``)."""

    def __init__(self, link: AutopilotLink, *, default_half_fov_deg: float,
                 waiting: Callable[[], AbstractContextManager]):
        self._link = link
        self._waiting = waiting
        self.default_half_fov_deg = default_half_fov_deg
        self._history: collections.deque[Telemetry] = collections.deque(maxlen=HISTORY)
        # The agent's thread reads the history directly (sample_stamped) while the loop appends to it.
        self._history_lock = threading.Lock()
        self._new_sample, self._new_ranges = Next(), Next()
        # Called with every new sample, on the loop (the flavours' setpoint streams).
        self.on_sample: list[Callable[[Telemetry], None]] = []
        self.yaw_deg = math.nan
        self.gimbal_tilt_deg = math.nan
        self.armed = False
        self.custom_mode = 0
        self.base_mode = 0
        self.autopilot_type = -1   # MAV_AUTOPILOT of the heartbeat; -1 before one came
        self.landed_state = 0
        self.gps_fix = -1          # GPS_RAW_INT fix_type; -1 while none came
        self.vehicle_ms: int | None = None   # the vehicle's clock (time_boot_ms) in its newest message
        self.sensors_present = 0
        self.sensors_health = 0
        self.home: tuple[float, float, float] | None = None
        self.heartbeat_wall = 0.0  # wall clock (monotonic) of the last heartbeat; 0 before the first
        # (number, the vehicle's clock then, text): the number tells lines that came after a mark.
        self._status_texts: collections.deque[tuple[int, int | None, str]] = collections.deque(maxlen=STATUS_TEXTS)
        self._status_count = 0
        self.gimbal_heard = False   # a GIMBAL_DEVICE_ATTITUDE_STATUS with an attitude came
        self._ranges: dict[int, RangeReading] = {}
        # OBSTACLE_DISTANCE messages not yet turned into readings, oldest first, with the yaw each came
        # at and the slots it uses: built when the ranges are asked for (a check every LiDAR period
        # in flight, none while the robot senses or computes), 36 readings a message. One that a
        # newer message overwrites in every slot is dropped unread.
        self._obstacle_pending: list[tuple[dict, float, frozenset[int]]] = []
        self._ranges_lock = threading.Lock()

    def handlers(self) -> dict[str, Callable[[int, dict], None]]:
        """The handler of every message this feed reads, by MAVLink name: ``handler(compid, fields)``."""
        return {"HEARTBEAT": self.on_heartbeat, "SYS_STATUS": self.on_sys_status, "GPS_RAW_INT": self.on_gps_raw_int,
                "ATTITUDE": self.on_attitude, "LOCAL_POSITION_NED": self.on_local_position_ned,
                "DISTANCE_SENSOR": self.on_distance_sensor, "HOME_POSITION": self.on_home_position,
                "EXTENDED_SYS_STATE": self.on_extended_sys_state, "STATUSTEXT": self.on_statustext,
                "GIMBAL_DEVICE_ATTITUDE_STATUS": self.on_gimbal_device_attitude_status,
                "OBSTACLE_DISTANCE": self.on_obstacle_distance}

    # ------------------------------------------------------------------ vehicle state
    def on_heartbeat(self, compid: int, f: dict) -> None:
        if compid != mavlink.MAV_COMP_ID_AUTOPILOT1:  # the gimbal or a camera may send their own heartbeats
            return
        self.heartbeat_wall = time.monotonic()
        self.autopilot_type = int(f.get("autopilot", -1))
        self.base_mode = int(f.get("base_mode", 0))
        self.armed = bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = int(f.get("custom_mode", 0))

    def on_attitude(self, compid: int, f: dict) -> None:
        self.yaw_deg = wrap_deg_exact(math.degrees(float(f.get("yaw", math.nan))))
        if compid == mavlink.MAV_COMP_ID_AUTOPILOT1:
            self.vehicle_ms = int(f.get("time_boot_ms", 0))

    def on_extended_sys_state(self, _compid: int, f: dict) -> None:
        self.landed_state = int(f.get("landed_state", 0))

    def on_sys_status(self, compid: int, f: dict) -> None:
        if compid != mavlink.MAV_COMP_ID_AUTOPILOT1:
            return
        self.sensors_present = int(f.get("onboard_control_sensors_present", 0))
        self.sensors_health = int(f.get("onboard_control_sensors_health", 0))

    def sensor_healthy(self, bit: int) -> bool:
        """Whether SYS_STATUS says the sensor or check ``bit`` (MAV_SYS_STATUS_SENSOR) is present and healthy."""
        return bool(self.sensors_present & bit and self.sensors_health & bit)

    def on_gps_raw_int(self, _compid: int, f: dict) -> None:
        self.gps_fix = int(f.get("fix_type", 0))

    def on_home_position(self, _compid: int, f: dict) -> None:
        self.home = (int(f.get("latitude", 0)) * 1e-7, int(f.get("longitude", 0)) * 1e-7,
                     int(f.get("altitude", 0)) * 1e-3)

    def on_statustext(self, _compid: int, f: dict) -> None:
        text = str(f.get("text", "")).rstrip("\x00")
        self._status_texts.append((self._status_count, self.vehicle_ms, text))
        self._status_count += 1
        log.info("autopilot %d says: %s", self._link.sysid, text)

    @property
    def status_texts(self) -> list[str]:
        """The autopilot's latest STATUSTEXT lines (arming refusals and the like)."""
        return [text for _, _, text in self._status_texts]

    def status_mark(self) -> int:
        """A mark for :meth:`recent_status`: lines that arrive from now on come after it."""
        return self._status_count

    def recent_status(self, since: int | None = None) -> str:
        """What the autopilot said with or after a failure, as " (autopilot said: ...)"; "" when nothing.

        ``since`` (a :meth:`status_mark` taken when the request went out): the lines that came after it.
        Without one: the lines of the last ``STATUS_RECENT_MS`` of the vehicle's clock. Never older lines:
        "Arming motors" is no reason for a gimbal command that failed after the take-off."""
        if since is not None:
            texts = [text for n, _, text in self._status_texts if n >= since]
        else:
            now = self.vehicle_ms
            texts = [text for _, ms, text in self._status_texts
                     if now is None or ms is None or ms >= now - STATUS_RECENT_MS]
        texts = texts[-3:]
        return f" (autopilot said: {' | '.join(texts)})" if texts else ""

    def on_gimbal_device_attitude_status(self, _compid: int, f: dict) -> None:
        q = f.get("q")
        if not q or len(q) != 4 or any(not math.isfinite(float(v)) for v in q):
            return
        w, x, y, z = (float(v) for v in q)
        self.gimbal_heard = True
        sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
        self.gimbal_tilt_deg = -math.degrees(math.asin(sin_pitch))

    def seconds_since_heartbeat(self) -> float:
        """Wall-clock seconds since the autopilot's last heartbeat (a link-health figure)."""
        return time.monotonic() - self.heartbeat_wall if self.heartbeat_wall else math.inf

    # ------------------------------------------------------------------ position samples
    def on_local_position_ned(self, _compid: int, f: dict) -> None:
        values = [float(f.get(k, math.nan)) for k in ("x", "y", "z", "vx", "vy", "vz")]
        if not all(math.isfinite(v) for v in values[:3]):
            return
        stamp = int(f.get("time_boot_ms", 0))
        self.vehicle_ms = stamp
        if self._history and stamp < self._history[-1].time_boot_ms:
            log.warning("autopilot %d clock went back from %d to %d ms: its history is dropped",
                        self._link.sysid, self._history[-1].time_boot_ms, stamp)
            with self._history_lock:
                self._history.clear()
        sample = Telemetry(stamp, *values, yaw_deg=self.yaw_deg, gimbal_tilt_deg=self.gimbal_tilt_deg,
                           armed=self.armed, custom_mode=self.custom_mode, landed_state=self.landed_state)
        with self._history_lock:
            self._history.append(sample)
        for hook in self.on_sample:
            hook(sample)
        self._new_sample.fire()

    def latest(self) -> Telemetry | None:
        """The newest telemetry sample, without waiting (not a method to act on in lockstep)."""
        return self._history[-1] if self._history else None

    def sample_stamped(self, after_ms: int) -> Telemetry | None:
        """The first sample stamped at or after ``after_ms`` if it has arrived, else None; without
        waiting, and callable from any thread."""
        found = None
        with self._history_lock:
            for sample in reversed(self._history):
                if sample.time_boot_ms < after_ms:
                    break
                found = sample
        return found

    async def telemetry(self, after_ms: int | None = None, timeout_s: float = 10.0) -> Telemetry:
        """The first sample stamped at or after ``after_ms``; with None, the next sample to arrive.

        ``timeout_s`` is wall-clock: it guards the link, not the vehicle.
        """
        deadline = time.monotonic() + timeout_s
        if after_ms is not None:
            sample = self.sample_stamped(after_ms)
            if sample is not None:
                return sample
        with self._waiting():
            while True:
                event = self._new_sample.event()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AutopilotTimeout(f"autopilot {self._link.sysid}: no telemetry stamped at or after "
                                           f"{after_ms} ms within {timeout_s:.1f} s")
                try:
                    await asyncio.wait_for(event.wait(), remaining)
                except asyncio.TimeoutError:
                    continue
                if after_ms is None:
                    return self._history[-1]
                sample = self.sample_stamped(after_ms)   # the first at or after it, not the newest
                if sample is not None:
                    return sample

    async def wait_until(self, predicate: Callable[[Telemetry], bool], timeout_s: float,
                         what: str, after_ms: int | None = None) -> Telemetry:
        """The first sample stamped at or after ``after_ms`` (default: the newest one) for which
        ``predicate`` holds (wall-clock guard ``timeout_s``). Samples are taken in stamp order, none
        skipped, so the one found does not depend on how many arrived together. After an ``await``
        in a coroutine, pass ``after_ms``: which sample is the newest then depends on how far MAVSDK
        has got with the step that carried the answer awaited."""
        deadline = time.monotonic() + timeout_s
        if after_ms is None:
            newest = self.latest()
            after = newest.time_boot_ms if newest is not None else None
        else:
            after = after_ms
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                last = self.latest()
                raise AutopilotTimeout(f"autopilot {self._link.sysid}: {what} not reached within {timeout_s:.0f} s "
                                       f"(last sample: {last})")
            sample = await self.telemetry(after_ms=after, timeout_s=remaining)
            if predicate(sample):
                return sample
            after = sample.time_boot_ms + 1

    # ------------------------------------------------------------------ range sensors
    def on_distance_sensor(self, _compid: int, f: dict) -> None:
        reading = ranges_mod.from_distance_sensor(f, default_half_fov_deg=self.default_half_fov_deg)
        if reading is not None:
            with self._ranges_lock:
                self._ranges[reading.sensor_id] = reading
            self._new_ranges.fire()

    def on_obstacle_distance(self, _compid: int, f: dict) -> None:
        yaw = self.yaw_deg if math.isfinite(self.yaw_deg) else 0.0
        slots = ranges_mod.obstacle_slots(f)
        with self._ranges_lock:
            pending = [p for p in self._obstacle_pending if not p[2] <= slots]
            pending.append((f, yaw, slots))
            self._obstacle_pending = pending
            if len(pending) > OBSTACLE_PENDING_MAX:
                # Nobody has asked for a while (on the ground, holding): apply them, to bound the list.
                self._apply_pending_obstacles()
        self._new_ranges.fire()

    def _current_readings(self) -> tuple[RangeReading, ...]:
        """Every sensor's newest reading, the pending OBSTACLE_DISTANCE messages applied as if each had
        been on arrival: newest first, each filling only the slots no newer message used."""
        with self._ranges_lock:
            self._apply_pending_obstacles()
            return tuple(self._ranges.values())

    def _apply_pending_obstacles(self) -> None:
        pending, self._obstacle_pending = self._obstacle_pending, []
        filled: set[int] = set()
        for f, yaw, _slots in reversed(pending):
            for reading in ranges_mod.from_obstacle_distance(f, yaw_deg=yaw):
                if reading.sensor_id not in filled:
                    filled.add(reading.sensor_id)
                    self._ranges[reading.sensor_id] = reading

    def obstacle_ranges(self) -> ObstacleRanges:
        """The newest reading of every range sensor heard so far."""
        readings = tuple(sorted(self._current_readings(), key=lambda r: r.sensor_id))
        stamp = min((r.time_boot_ms for r in readings), default=0)
        return ObstacleRanges(stamp, readings)

    def ranges_stamped(self, after_ms: int) -> ObstacleRanges | None:
        """Ranges whose every reading is stamped at or after ``after_ms`` if they have arrived, else None;
        without waiting, and callable from any thread."""
        current = self.obstacle_ranges()
        return current if current.readings and current.time_boot_ms >= after_ms else None

    async def wait_ranges(self, after_ms: int = 0, timeout_s: float = 10.0) -> ObstacleRanges:
        """Ranges whose every reading is stamped at or after ``after_ms``."""
        deadline = time.monotonic() + timeout_s
        while True:
            current = self.ranges_stamped(after_ms)
            if current is not None:
                return current
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AutopilotTimeout(f"autopilot {self._link.sysid}: no range readings stamped at or after "
                                       f"{after_ms} ms within {timeout_s:.1f} s")
            try:
                await asyncio.wait_for(self._new_ranges.event().wait(), remaining)
            except asyncio.TimeoutError:
                pass
