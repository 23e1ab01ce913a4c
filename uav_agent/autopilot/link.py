"""The autopilot link: one interface (:class:`AutopilotLink`) and the MAVSDK machinery both flavours share.

Everything goes through one MAVSDK 4.x connection. MAVSDK gives the connection and finds the system;
its MavlinkDirect plugin carries the rest, because MAVSDK's plugins hide it or do it on their own
wall-clock timers: telemetry with its ``time_boot_ms`` stamp (the agent must act on telemetry stamped at
the current simulated time, and MAVSDK's Telemetry structs drop the stamp), DISTANCE_SENSOR and
OBSTACLE_DISTANCE, position setpoints sent when the vehicle's clock says so, and the command and
parameter protocols, answered and repeated on the vehicle's clock (MAVSDK's action plugin repeats a
command after 0.5 s of the wall clock: on a loaded machine a lockstep vehicle got a second take-off).
On a ``udpin`` URL the link's own socket (``transport.py``) decodes the messages the link acts on
itself (pymavlink) and hands MAVSDK the rest: MavlinkDirect would pass them on as JSON through two
more threads, a cost paid for every message of every lockstep step.

Link-health guards (how long to wait for a heartbeat, an ack, a connection) run on the wall clock;
what the vehicle does (how long a move took) is measured on its own clock, ``time_boot_ms``.
"""

from __future__ import annotations

import abc
import asyncio
import collections
import contextlib
import json
import logging
import math
import threading
import time
from typing import Any, Callable

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from pymavlink.dialects.v20 import common as mavlink_common

from . import ranges as ranges_mod
from .transport import UdpRawTransport, parse_udpin
from .types import AutopilotError, AutopilotTimeout, ObstacleRanges, RangeReading, Telemetry

log = logging.getLogger("uav_agent.autopilot")

MESSAGE_IDS = {"SET_POSITION_TARGET_LOCAL_NED": 84, "COMMAND_LONG": 76, "REQUEST_DATA_STREAM": 66,
               "PARAM_REQUEST_READ": 20, "PARAM_SET": 23}
MAV_PARAM_TYPE_REAL32 = 9
# Requests (commands, parameters) are sent again when the vehicle's clock has moved on this far without
# an answer: in lockstep a vehicle that stepped a whole second without answering has lost the request,
# so whether it is repeated depends on simulated time only, never on how loaded this machine is (MAVSDK's
# own command sender repeats after 0.5 s of the wall clock, which put duplicate take-offs into a run).
RETRY_VEHICLE_MS = 1000
RETRY_WALL_S = 1.0         # the same while the vehicle's clock is not known yet
REQUEST_GUARD_WALL_S = 10.0  # wall seconds one try may wait while the vehicle's clock stands still
COMMAND_TRIES = 5
PARAM_TRIES = 3
# What the link takes in through MavlinkDirect, with the ids the transport counts them by.
SUBSCRIBED = {"HEARTBEAT": 0, "SYS_STATUS": 1, "GPS_RAW_INT": 24, "ATTITUDE": 30, "LOCAL_POSITION_NED": 32,
              "DISTANCE_SENSOR": 132, "HOME_POSITION": 242, "EXTENDED_SYS_STATE": 245, "STATUSTEXT": 253,
              "GIMBAL_DEVICE_ATTITUDE_STATUS": 285, "OBSTACLE_DISTANCE": 330, "PARAM_VALUE": 22,
              "COMMAND_ACK": 77}
# Telemetry only the link reads (no MAVSDK plugin is used but MavlinkDirect): with the link's own
# transport MAVSDK is not given these at all. It still gets what its core answers or watches
# (HEARTBEAT, COMMAND_ACK, PARAM_VALUE, STATUSTEXT, AUTOPILOT_VERSION, TIMESYNC, and anything unknown).
TELEMETRY_ONLY = frozenset({1, 2, 24, 30, 31, 32, 33, 42, 74, 132, 141, 147, 242, 245, 281, 285, 330})
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
              5: "IN_PROGRESS", 6: "CANCELLED"}
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LAND = 21
MAV_CMD_SET_MESSAGE_INTERVAL = 511
OBSTACLE_PENDING_MAX = 16  # OBSTACLE_DISTANCE messages with slots of their own kept unread, at most
HANDOVER_WALL_S = 0.5    # wall seconds MAVSDK may take to hand a queued message to the transport
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000
MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE = 1001
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
# Gimbal-manager flags: roll and pitch held in the earth frame, so that "tilt below the horizon"
# stays below the horizon while the body pitches to accelerate; yaw follows the body.
GIMBAL_MANAGER_FLAGS_ROLL_LOCK = 4
GIMBAL_MANAGER_FLAGS_PITCH_LOCK = 8

# Wall seconds between looks at a state the link waits for (a mode, armed, health). Short, so that an
# agent stepping a simulation in lockstep sees the change within the same step (see motion.Vehicle.call).
POLL_S = 0.005
_HISTORY = 4096  # telemetry samples kept: at 50 Hz that is over a minute of simulated time

_mavsdk_logging_routed = False


def _route_mavsdk_logging() -> None:
    """Send libmavsdk's own log lines to Python logging instead of raw stderr (once per process)."""
    global _mavsdk_logging_routed
    if _mavsdk_logging_routed:
        return
    try:
        from mavsdk.logging import LogLevel, log_subscribe
    except ImportError:  # pragma: no cover - older bindings print to stderr, which is harmless
        return
    mlog = logging.getLogger("mavsdk")
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

    def handler(level, message, _file, _line):
        mlog.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)
    _mavsdk_logging_routed = True


def wrap_yaw_deg(yaw_deg: float) -> float:
    """Yaw in (-180, 180]."""
    y = math.fmod(yaw_deg, 360.0)
    if y <= -180.0:
        y += 360.0
    elif y > 180.0:
        y -= 360.0
    return y


def _command_fields(command: int, params) -> dict:
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    # MAVLink's "unset" parameter is NaN; JSON has none, and MavlinkDirect reads null as NaN.
    return {"command": command, **{f"param{i + 1}": (v if math.isfinite(v) else None) for i, v in enumerate(p)}}


def yaw_error_deg(a_deg: float, b_deg: float) -> float:
    return abs(wrap_yaw_deg(a_deg - b_deg))


class _Next:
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


class AutopilotLink(abc.ABC):
    """One vehicle's autopilot, as the agent sees it. Every method is a coroutine unless noted.

    Lifecycle: ``connect`` -> ``wait_healthy`` -> ``arm`` -> ``takeoff(alt)`` (which leaves the vehicle
    hovering in the mode that follows ``set_position_ned``) -> any number of ``set_position_ned`` /
    ``set_gimbal`` -> ``land`` -> ``close``. See ``uav_agent/autopilot/README.md`` for the contract.
    """

    flavour: str = "abstract"

    def __init__(self, url: str, *, system_id: int | None = None, default_half_fov_deg: float = 30.0,
                 connect_timeout_s: float = 30.0):
        self.url = url
        self.system_id = system_id
        self.default_half_fov_deg = default_half_fov_deg
        self.connect_timeout_s = connect_timeout_s
        self._mavsdk: Mavsdk | None = None
        self._transport: UdpRawTransport | None = None
        self._requests_started = 0
        self._requests_answered = 0
        # Waits for something only the vehicle's next messages can bring (see waiting_for_vehicle).
        self.vehicle_waits_started = 0
        self._vehicle_waits_active = 0
        self._messages_started: collections.Counter = collections.Counter()
        self._system = None
        self._direct: MavlinkDirect | None = None
        self._subscriptions: list[Any] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sysid = 0
        self._own_sysid = 245
        self._own_compid = 190
        self._packer = mavlink_common.MAVLink(None, srcSystem=self._own_sysid, srcComponent=self._own_compid)
        self._history: collections.deque[Telemetry] = collections.deque(maxlen=_HISTORY)
        # The agent's thread reads the history directly (sample_stamped) while the loop appends to it.
        self._history_lock = threading.Lock()
        self._incoming: list[tuple[str, int, int, dict | str]] = []
        self._incoming_lock = threading.Lock()
        self._drain_scheduled = False
        # Subscribed messages MAVSDK passed on, by (system id, message id).
        self._heard: collections.Counter = collections.Counter()
        self._new_sample, self._dispatched, self._new_ranges = _Next(), _Next(), _Next()
        self._yaw_deg = math.nan
        self._gimbal_tilt_deg = math.nan
        self._armed = False
        self._custom_mode = 0
        self._base_mode = 0
        self._autopilot_type = -1
        self._landed_state = 0
        self._gps_fix = -1
        self._params: dict[str, float] = {}
        self._param_answers: collections.Counter = collections.Counter()   # PARAM_VALUEs heard, by name
        self._acks: collections.Counter = collections.Counter()            # final COMMAND_ACKs, by command
        self._acks_in_progress: collections.Counter = collections.Counter()
        self._ack_results: dict[int, int] = {}
        self._vehicle_ms: int | None = None   # the vehicle's clock (time_boot_ms) in its newest message
        self._sensors_present = 0
        self._sensors_health = 0
        self._home: tuple[float, float, float] | None = None
        self._gimbal_control = False
        self._speed_baseline: dict[str, float] | None = None
        self._heartbeat_wall = 0.0
        self._ranges: dict[int, RangeReading] = {}
        # OBSTACLE_DISTANCE messages not yet turned into readings, oldest first, with the yaw each came
        # at and the slots it uses: built when the ranges are asked for (a check every LiDAR period
        # in flight, none while the robot senses or computes), 36 readings a message. One that a
        # newer message overwrites in every slot is dropped unread.
        self._obstacle_pending: list[tuple[dict, float, frozenset[int]]] = []
        self._ranges_lock = threading.Lock()
        self._status_texts: collections.deque[str] = collections.deque(maxlen=20)
        self._on_sample: list[Callable[[Telemetry], None]] = []

    # ------------------------------------------------------------------ connection
    async def connect(self) -> None:
        """Open the MAVLink connection and wait (wall clock) for the autopilot's first heartbeat."""
        _route_mavsdk_logging()
        self._loop = asyncio.get_running_loop()
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        udpin = parse_udpin(self.url)
        if udpin is not None:
            # Our own socket under MAVSDK, so that the packets it sends can be counted (lockstep gate).
            self._transport = UdpRawTransport(self._mavsdk._mavsdk, *udpin)
            if self.system_id is not None:
                # The system is known: its messages are taken in from the first datagram, so that the
                # heartbeat by which MAVSDK finds it is also the one the wait below looks for, not the
                # next (before the mission clock starts a vehicle sends nothing but heartbeats: a real
                # autopilot one a second, flight-sim's pre-roll one per 0.05 s; when it sent one per
                # 0.25-0.35 s, the wait for the next was ~0.3 s of every agent's start).
                self._sysid = self.system_id
                self._transport.listen(SUBSCRIBED.values(), self._on_decoded, withhold_ids=TELEMETRY_ONLY)
            await self._mavsdk.add_any_connection("raw://")
        else:
            await self._mavsdk.add_any_connection(self.url)
        self._system = await self._find_system(self.connect_timeout_s)
        self._sysid = await self._system.get_system_id()
        self._direct = MavlinkDirect(self._system._system)
        if self._transport is None:
            for name in SUBSCRIBED:
                self._subscribe(name)
        elif self.system_id is None:   # found by its heartbeat: listened to from now on
            self._transport.listen(SUBSCRIBED.values(), self._on_decoded, withhold_ids=TELEMETRY_ONLY)
        # What went through MAVSDK before the subscriptions existed never reaches them: count from here.
        self.forget_untaken_input()
        deadline = time.monotonic() + self.connect_timeout_s
        while self._heartbeat_wall == 0.0:
            if time.monotonic() > deadline:
                raise AutopilotTimeout(f"{self.url}: no HEARTBEAT from system {self._sysid} within "
                                       f"{self.connect_timeout_s:.0f} s")
            await asyncio.sleep(0.05)
        self._check_flavour()
        await self._after_connect()
        log.info("connected to %s autopilot, system %d, on %s", self.flavour, self._sysid, self.url)

    async def _find_system(self, timeout_s: float):
        if self.system_id is None:
            system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
            if system is None:
                raise AutopilotTimeout(f"{self.url}: no autopilot heard within {timeout_s:.0f} s")
            return system
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for system in await self._mavsdk.get_systems():
                if await system.get_system_id() == self.system_id and await system.has_autopilot():
                    return system
            await asyncio.sleep(0.02)
        raise AutopilotTimeout(f"{self.url}: no autopilot with system id {self.system_id} within {timeout_s:.0f} s")

    def _check_flavour(self) -> None:
        """Refuse a flavour that does not match the autopilot's HEARTBEAT (MAV_AUTOPILOT)."""

    async def _after_connect(self) -> None:
        """Flavour hook: ask for streams, configure the vehicle."""

    async def close(self) -> None:
        """Drop every subscription and the MAVSDK instance. Safe to call twice."""
        if self._direct is not None:
            for handle in self._subscriptions:
                self._direct.unsubscribe_message(handle)
            self._subscriptions.clear()
            self._direct.destroy()
            self._direct = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    async def __aenter__(self):
        await self.connect()
        return self

    async def __aexit__(self, *exc):
        await self.close()

    # ------------------------------------------------------------------ incoming messages
    def _subscribe(self, name: str) -> None:
        msgid = SUBSCRIBED[name]

        def callback(msg: MavlinkMessage, _user_data) -> None:
            # MAVSDK's receive thread: queue the message for the event loop untouched. One wake-up of
            # the loop takes in all that queued meanwhile (a step's worth of telemetry comes in a burst),
            # in arrival order. Counted once its drain is scheduled (input_taken_in relies on that).
            with self._incoming_lock:
                self._incoming.append((name, msg.system_id, msg.component_id, msg.fields_json))
                schedule, self._drain_scheduled = not self._drain_scheduled, True
            if schedule:
                self._loop.call_soon_threadsafe(self._drain)
            with self._incoming_lock:
                self._heard[msg.system_id, msgid] += 1

        self._subscriptions.append(self._direct.subscribe_message(name, callback))

    def _on_decoded(self, messages) -> None:
        # The transport's receive thread, one datagram's subscribed messages (decoded by pymavlink):
        # queued and counted in one go, like MavlinkDirect's messages.
        with self._incoming_lock:
            for name, sysid, compid, msgid, fields in messages:
                if name is not None:
                    self._incoming.append((name, sysid, compid, fields))
                self._heard[sysid, msgid] += 1
            schedule, self._drain_scheduled = not self._drain_scheduled, True
        if schedule:
            self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._incoming_lock:
            batch, self._incoming = self._incoming, []
            self._drain_scheduled = False
        if self._direct is None and self._transport is None:
            return   # closed since they were queued: their handlers would answer on a link that is gone
        for item in batch:
            self._dispatch(*item)

    def _dispatch(self, name: str, sysid: int, compid: int, fields: dict | str) -> None:
        """One message for its handler: ``fields`` as a dict (decoded by the transport) or as
        MavlinkDirect's JSON."""
        if sysid != self._sysid:
            return
        if isinstance(fields, str):
            try:
                fields = json.loads(fields)
            except ValueError:
                log.warning("unreadable %s from %d/%d", name, sysid, compid)
                return
        handler = getattr(self, f"_on_{name.lower()}", None)
        if handler is not None:
            handler(compid, fields)
        self._dispatched.fire()

    async def until_state(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Return once ``condition()`` holds, looking again after every message from the vehicle.

        Event-driven rather than polled on the wall clock: a lockstep agent that lets the loop run
        after each step (``motion.Vehicle.call``) then sees the change in the step that made it, on a
        loaded machine as on an idle one. ``timeout_s`` is a wall-clock guard on the link."""
        deadline = time.monotonic() + timeout_s
        if condition():
            return
        with self._waiting_for_vehicle():
            while not condition():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AutopilotTimeout(f"autopilot {self._sysid}: {what} within {timeout_s:.0f} s"
                                           + self.recent_status())
                await self.next_message(min(remaining, 1.0))

    @contextlib.contextmanager
    def _waiting_for_vehicle(self):
        self.vehicle_waits_started += 1
        self._vehicle_waits_active += 1
        try:
            yield
        finally:
            self._vehicle_waits_active -= 1

    def waiting_for_vehicle(self, since: int) -> bool:
        """Whether a wait begun after the ``since``-th (``vehicle_waits_started``) is waiting for the
        vehicle's next messages: a lockstep caller then lets time pass at once, since nothing else
        can end it."""
        return self.vehicle_waits_started > since and self._vehicle_waits_active > 0

    def answers_heard(self) -> int:
        """How many answers to requests (COMMAND_ACKs, final or in progress, and PARAM_VALUEs) arrived."""
        return sum(self._acks.values()) + sum(self._acks_in_progress.values()) + sum(self._param_answers.values())

    async def next_message(self, timeout_s: float) -> None:
        """Wait for the next message the link dispatches (or ``timeout_s`` wall seconds)."""
        try:
            await asyncio.wait_for(self._dispatched.event().wait(), timeout_s)
        except asyncio.TimeoutError:
            pass

    def _on_heartbeat(self, compid: int, f: dict) -> None:
        if compid != 1:  # the gimbal or a camera may send their own heartbeats
            return
        self._heartbeat_wall = time.monotonic()
        self._autopilot_type = int(f.get("autopilot", -1))
        self._base_mode = int(f.get("base_mode", 0))
        self._armed = bool(self._base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self._custom_mode = int(f.get("custom_mode", 0))

    def _on_attitude(self, compid: int, f: dict) -> None:
        self._yaw_deg = wrap_yaw_deg(math.degrees(float(f.get("yaw", math.nan))))
        if compid == 1:
            self._vehicle_ms = int(f.get("time_boot_ms", 0))

    def _on_command_ack(self, compid: int, f: dict) -> None:
        if compid != 1 or int(f.get("target_system", 0)) not in (0, self._own_sysid):
            return   # another component's answer, or an answer to another ground station
        command, result = int(f.get("command", -1)), int(f.get("result", -1))
        if result == MAV_RESULT_IN_PROGRESS:
            self._acks_in_progress[command] += 1
            return
        self._ack_results[command] = result
        self._acks[command] += 1

    def _on_extended_sys_state(self, _compid: int, f: dict) -> None:
        self._landed_state = int(f.get("landed_state", 0))

    def _on_sys_status(self, compid: int, f: dict) -> None:
        if compid != 1:
            return
        self._sensors_present = int(f.get("onboard_control_sensors_present", 0))
        self._sensors_health = int(f.get("onboard_control_sensors_health", 0))

    def sensor_healthy(self, bit: int) -> bool:
        """Whether SYS_STATUS says the sensor or check ``bit`` (MAV_SYS_STATUS_SENSOR) is present and healthy."""
        return bool(self._sensors_present & bit and self._sensors_health & bit)

    def _on_param_value(self, compid: int, f: dict) -> None:
        if compid != 1:
            return
        name = str(f.get("param_id", "")).rstrip("\x00")
        self._params[name] = float(f.get("param_value", math.nan))
        self._param_answers[name] += 1

    async def _exchange(self, send: Callable[[int], None], answered: Callable[[], bool], what: str, tries: int,
                        in_progress: Callable[[], bool] = lambda: False) -> None:
        """Send a request (``send(attempt)``) and wait until ``answered()``, sending it again after
        ``RETRY_VEHICLE_MS`` of the vehicle's clock without an answer (never once ``in_progress()``: the
        vehicle said it is working on it), ``tries`` times in all."""
        for attempt in range(tries):
            lost = self._vehicle_timer(RETRY_VEHICLE_MS, RETRY_WALL_S)

            def answered_or_lost() -> bool:
                return answered() or (not in_progress() and lost())

            self.expect_request()
            try:
                send(attempt)
                await self.until_state(answered_or_lost, REQUEST_GUARD_WALL_S, f"{what}: no answer")
            except AutopilotTimeout:
                continue
            finally:
                self.request_answered()
            if answered():
                return
        raise AutopilotTimeout(f"autopilot {self._sysid}: {what} not answered after {tries} tries"
                               + self.recent_status())

    def _vehicle_timer(self, ms: int, wall_s: float) -> Callable[[], bool]:
        """A check, from now, of whether the vehicle's clock has moved on by ``ms`` (``wall_s`` of the wall
        clock while the vehicle's is not known)."""
        start_ms, start_wall = self._vehicle_ms, time.monotonic()

        def passed() -> bool:
            if start_ms is None or self._vehicle_ms is None:
                return time.monotonic() - start_wall >= wall_s
            return self._vehicle_ms - start_ms >= ms

        return passed

    async def after_vehicle_ms(self, ms: int) -> None:
        """Return once the vehicle's clock has moved on by ``ms`` (the wall clock while it is unknown)."""
        await self.until_state(self._vehicle_timer(ms, ms / 1000.0), REQUEST_GUARD_WALL_S + ms / 1000.0,
                               f"{ms} ms of the vehicle's clock")

    async def _param_exchange(self, name: str, message: str, fields: dict) -> float:
        """Send a parameter request and wait for the vehicle's PARAM_VALUE for ``name`` (sent again,
        as MAVLink's parameter protocol does, when no answer comes)."""
        heard = self._param_answers[name]
        await self._exchange(lambda _attempt: self.send_message(message, fields),
                             lambda: self._param_answers[name] > heard, f"parameter {name}", PARAM_TRIES)
        return self._params[name]

    async def get_param(self, name: str) -> float:
        """The vehicle's value of parameter ``name`` (PARAM_REQUEST_READ -> PARAM_VALUE)."""
        return await self._param_exchange(name, "PARAM_REQUEST_READ", {"param_id": name, "param_index": -1})

    async def set_param(self, name: str, value: float) -> float:
        """Set a REAL32 parameter (PARAM_SET); returns the value the vehicle echoes."""
        return await self._param_exchange(name, "PARAM_SET", {"param_id": name, "param_value": float(value),
                                                              "param_type": MAV_PARAM_TYPE_REAL32})

    def _on_gps_raw_int(self, _compid: int, f: dict) -> None:
        self._gps_fix = int(f.get("fix_type", 0))

    def _on_home_position(self, _compid: int, f: dict) -> None:
        self._home = (int(f.get("latitude", 0)) * 1e-7, int(f.get("longitude", 0)) * 1e-7,
                      int(f.get("altitude", 0)) * 1e-3)

    def _on_statustext(self, _compid: int, f: dict) -> None:
        text = str(f.get("text", "")).rstrip("\x00")
        self._status_texts.append(text)
        log.info("autopilot %d says: %s", self._sysid, text)

    def _on_gimbal_device_attitude_status(self, _compid: int, f: dict) -> None:
        q = f.get("q")
        if not q or len(q) != 4 or any(not math.isfinite(float(v)) for v in q):
            return
        w, x, y, z = (float(v) for v in q)
        sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
        self._gimbal_tilt_deg = -math.degrees(math.asin(sin_pitch))

    def _on_local_position_ned(self, _compid: int, f: dict) -> None:
        values = [float(f.get(k, math.nan)) for k in ("x", "y", "z", "vx", "vy", "vz")]
        if not all(math.isfinite(v) for v in values[:3]):
            return
        stamp = int(f.get("time_boot_ms", 0))
        self._vehicle_ms = stamp
        if self._history and stamp < self._history[-1].time_boot_ms:
            log.warning("autopilot %d clock went back from %d to %d ms: its history is dropped",
                        self._sysid, self._history[-1].time_boot_ms, stamp)
            with self._history_lock:
                self._history.clear()
        sample = Telemetry(stamp, *values, yaw_deg=self._yaw_deg, gimbal_tilt_deg=self._gimbal_tilt_deg,
                           armed=self._armed, custom_mode=self._custom_mode, landed_state=self._landed_state)
        with self._history_lock:
            self._history.append(sample)
        for hook in self._on_sample:
            hook(sample)
        self._new_sample.fire()

    def _on_distance_sensor(self, _compid: int, f: dict) -> None:
        reading = ranges_mod.from_distance_sensor(f, default_half_fov_deg=self.default_half_fov_deg)
        if reading is not None:
            with self._ranges_lock:
                self._ranges[reading.sensor_id] = reading
            self._ranges_changed()

    def _on_obstacle_distance(self, _compid: int, f: dict) -> None:
        yaw = self._yaw_deg if math.isfinite(self._yaw_deg) else 0.0
        slots = ranges_mod.obstacle_slots(f)
        with self._ranges_lock:
            pending = [p for p in self._obstacle_pending if not p[2] <= slots]
            pending.append((f, yaw, slots))
            self._obstacle_pending = pending
            if len(pending) > OBSTACLE_PENDING_MAX:
                # Nobody has asked for a while (on the ground, holding): apply them, to bound the list.
                self._apply_pending_obstacles()
        self._ranges_changed()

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

    def _ranges_changed(self) -> None:
        self._new_ranges.fire()

    # ------------------------------------------------------------------ telemetry
    @property
    def sysid(self) -> int:
        return self._sysid

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def custom_mode(self) -> int:
        return self._custom_mode

    @property
    def status_texts(self) -> list[str]:
        """The autopilot's latest STATUSTEXT lines (arming refusals and the like)."""
        return list(self._status_texts)

    @property
    def transport(self) -> UdpRawTransport | None:
        """The link's own UDP transport (udpin URLs), which can hold packets at lockstep boundaries."""
        return self._transport

    def expect_request(self, count: int = 1) -> None:
        """Say that a request (a command or a parameter read/write, answered by the vehicle) is about to
        be handed to MAVSDK; :meth:`requests_on_the_wire` then tells when it has really gone out."""
        self._requests_started += count

    @property
    def requests_answered(self) -> int:
        """How many started requests have ended (answered, or given up)."""
        return self._requests_answered

    def request_answered(self, count: int = 1) -> None:
        self._requests_answered += count

    def requests_unanswered(self) -> bool:
        """Whether a request started is still waiting for the vehicle's answer."""
        return self._requests_answered < self._requests_started

    def messages_on_the_wire(self) -> bool:
        """Whether every message and request this link started has left MAVSDK (True without a
        counting transport). A lockstep agent waits for it before it lets time pass."""
        if self._transport is None:
            return True
        handed = self._transport.handed
        return self.requests_on_the_wire() and all(handed[m] >= n for m, n in self._messages_started.items())

    def input_taken_in(self) -> bool:
        """Whether every datagram that reached the link's socket has gone through MAVSDK and every
        subscribed message in it is queued for the loop (True without a counting transport, where
        this cannot be known). After that, ``LinkRunner.settle`` lets the loop act on all of it."""
        transport = self._transport
        if transport is None:
            return True
        if transport.input_pending():
            return False
        with self._incoming_lock:
            return all(self._heard[self._sysid, m] >= transport.received[self._sysid, m] for m in SUBSCRIBED.values())

    def wait_input_taken_in(self, timeout_s: float) -> bool:
        """Wait (wall clock) until :meth:`input_taken_in`; False at the timeout."""
        transport = self._transport
        return True if transport is None else transport.wait_input(self.input_taken_in, timeout_s)

    def forget_untaken_input(self) -> list[int]:
        """Take the input counts as equal again (after packets MAVSDK dropped, e.g. a bad checksum, so
        that later steps do not wait for them); returns the ids that were short."""
        transport = self._transport
        if transport is None:
            return []
        short = []
        with self._incoming_lock:
            for m in SUBSCRIBED.values():
                if self._heard[self._sysid, m] < transport.received[self._sysid, m]:
                    short.append(m)
                    self._heard[self._sysid, m] = transport.received[self._sysid, m]
        return short

    def requests_on_the_wire(self) -> bool:
        """Whether every request started so far has left MAVSDK (always True without a counting transport)."""
        return self._transport is None or self._transport.requests_handed >= self._requests_started

    @property
    def packets_sent(self) -> int | None:
        """MAVLink packets sent to the vehicle so far (its ``mavlink_seq``), None where not counted
        (a serial or TCP URL: real hardware, where no lockstep gate waits for them)."""
        return self._transport.packets_sent if self._transport is not None else None

    @property
    def home(self) -> tuple[float, float, float] | None:
        """Home (the origin of the local NED frame) as (lat deg, lon deg, alt AMSL m), once reported."""
        return self._home

    def seconds_since_heartbeat(self) -> float:
        """Wall-clock seconds since the autopilot's last heartbeat (a link-health figure)."""
        return time.monotonic() - self._heartbeat_wall if self._heartbeat_wall else math.inf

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
        with self._waiting_for_vehicle():
            while True:
                event = self._new_sample.event()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AutopilotTimeout(f"autopilot {self._sysid}: no telemetry stamped at or after "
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
                raise AutopilotTimeout(f"autopilot {self._sysid}: {what} not reached within {timeout_s:.0f} s "
                                       f"(last sample: {last})")
            sample = await self.telemetry(after_ms=after, timeout_s=remaining)
            if predicate(sample):
                return sample
            after = sample.time_boot_ms + 1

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
                raise AutopilotTimeout(f"autopilot {self._sysid}: no range readings stamped at or after "
                                       f"{after_ms} ms within {timeout_s:.1f} s")
            try:
                await asyncio.wait_for(self._new_ranges.event().wait(), remaining)
            except asyncio.TimeoutError:
                pass

    # ------------------------------------------------------------------ outgoing messages
    def send_message(self, name: str, fields: dict) -> None:
        """Send one MAVLink message to the autopilot now.

        With the link's own transport (``udpin``) the message is packed here (pymavlink) and handed to
        the transport at once, which numbers it in the one sequence it keeps for everything it sends
        (and holds it in lockstep until the next time request counts it). Otherwise MavlinkDirect
        queues it and MAVSDK's thread hands it over a moment later; with a counting transport this
        then returns once it has.

        Why wait there: the transport's counts by message id include what MAVSDK sends on its own (its
        COMMAND_LONG asking for AUTOPILOT_VERSION at connect, say), so "as many handed as started" was
        true before this message was, and now and then a command left a step late (an arm, an
        OFFBOARD switch, a gimbal configure 0.1 s later in 1 run of 4)."""
        msgid = MESSAGE_IDS.get(name)
        if msgid is not None:
            self._messages_started[msgid] += 1
        transport = self._transport
        handed_before = transport.handed[msgid] if transport is not None and msgid is not None else None
        body = {"target_system": self._sysid, "target_component": 1, **fields}
        if transport is not None and msgid is not None:
            # Through MavlinkDirect it went as JSON to MAVSDK's threads and came back as bytes a moment
            # later, while this loop waited.
            entry = mavlink_common.mavlink_map[msgid]
            values = (body.get(f, 0) for f in entry.fieldnames)
            # char[] fields go as bytes; None (JSON's stand-in for MAVLink's unset NaN) as NaN again.
            msg = entry(*(v.encode() if isinstance(v, str) else math.nan if v is None else v for v in values))
            transport.send_packed(msg.pack(self._packer))
            return
        if self._direct is None:
            raise AutopilotError(f"{self.url}: the link is closed; {name} not sent")
        self._direct.send_message(MavlinkMessage(name, self._own_sysid, self._own_compid, self._sysid, 1,
                                                 json.dumps(body)))
        if handed_before is not None:
            transport.wait_handed(msgid, handed_before, HANDOVER_WALL_S)

    async def command_long(self, command: int, *params: float, check: bool = True) -> int:
        """COMMAND_LONG with up to 7 params, and its final COMMAND_ACK; returns MAV_RESULT.

        The command protocol on the link's own messages rather than MAVSDK's command sender: the ack is
        taken in like all telemetry, in the step that carries it, and a lost command is repeated on the
        vehicle's clock (``_exchange``), with ``confirmation`` counting the tries as MAVLink asks.
        With ``check`` a result other than ACCEPTED raises :class:`AutopilotError`.
        """
        fields = _command_fields(command, params)
        acks, in_progress = self._acks[command], self._acks_in_progress[command]
        await self._exchange(lambda attempt: self.send_message("COMMAND_LONG", {**fields, "confirmation": attempt}),
                             lambda: self._acks[command] > acks, f"command {command}", COMMAND_TRIES,
                             in_progress=lambda: self._acks_in_progress[command] > in_progress)
        result = self._ack_results[command]
        if check and result != 0:
            raise AutopilotError(f"autopilot {self._sysid}: command {command} {MAV_RESULT.get(result, result)}"
                                 + self.recent_status())
        return result

    def recent_status(self) -> str:
        """The autopilot's latest STATUSTEXT lines, as " (autopilot said: ...)"; "" when it said nothing."""
        texts = self.status_texts[-3:]
        return f" (autopilot said: {' | '.join(texts)})" if texts else ""

    async def set_message_interval(self, message_id: int, rate_hz: float) -> int:
        """Ask for a stream at ``rate_hz`` (per second of the vehicle's clock); returns MAV_RESULT."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return await self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us, check=False)

    async def set_mode(self, custom_mode: int, *, main_mode: int | None = None, sub_mode: int = 0,
                       timeout_s: float = 10.0) -> None:
        """DO_SET_MODE and wait (wall clock) until the heartbeat shows ``custom_mode``."""
        p2 = float(main_mode if main_mode is not None else custom_mode)
        await self.command_long(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, float(sub_mode))
        await self.until_state(lambda: self._custom_mode == custom_mode, timeout_s,
                               f"mode {custom_mode} accepted but the heartbeat does not show it")

    # The parameters that cap the speed in the position-following mode, per flavour (see set_speed_factor).
    SPEED_PARAMS: tuple[str, ...] = ()

    async def set_speed_factor(self, factor: float) -> bool:
        """Fly ``factor`` times the autopilot's own speed limits (1 restores them); False if refused.

        In OFFBOARD / GUIDED both autopilots fly position setpoints at their maximum speed parameters,
        not at a DO_CHANGE_SPEED request, so fv_CFA scales those parameters (read once, then restored).
        """
        if not self.SPEED_PARAMS:
            return False
        # The parameter protocol on the link's own messages, not MAVSDK's param plugin: its answers
        # are then taken in like all telemetry, in the step that carries them (lockstep).
        try:
            if self._speed_baseline is None:
                self._speed_baseline = {}
                for name in self.SPEED_PARAMS:
                    self._speed_baseline[name] = await self.get_param(name)
            for name, base in self._speed_baseline.items():
                value = await self.set_param(name, base * factor)
                if not math.isclose(value, base * factor, rel_tol=1e-5):
                    raise AutopilotError(f"{name} is {value} after asking for {base * factor}")
        except AutopilotError as exc:  # AutopilotTimeout included: unknown parameter or no answer
            log.warning("autopilot %d: speed factor %.2f refused (%s)", self._sysid, factor, exc)
            return False
        return True

    def command_nowait(self, command: int, *params: float) -> None:
        """COMMAND_LONG sent once, its ack not waited for: for a command the vehicle has accepted before,
        so that asking for it again costs no round trip (and, in lockstep, no tick of mission time)."""
        self.send_message("COMMAND_LONG", {**_command_fields(command, params), "confirmation": 0})

    async def _command_arm(self) -> str | None:
        """One COMPONENT_ARM_DISARM(1): None when accepted, else the autopilot's answer."""
        result = await self.command_long(MAV_CMD_COMPONENT_ARM_DISARM, 1.0, check=False)
        return None if result == 0 else MAV_RESULT.get(result, str(result)) + self.recent_status()

    def _gimbal_params(self, tilt_deg: float) -> tuple[float, ...]:
        tilt = max(0.0, min(90.0, float(tilt_deg)))
        return (-tilt, 0.0, math.nan, math.nan, GIMBAL_MANAGER_FLAGS_ROLL_LOCK | GIMBAL_MANAGER_FLAGS_PITCH_LOCK,
                0.0, 0.0)

    async def set_gimbal(self, tilt_deg: float, wait: bool = True) -> None:
        """Gimbal tilt below the horizon, degrees (0 horizon .. 90 down), yaw following the body.

        ``wait=False`` sends it without waiting for the ack once an earlier call has been accepted.
        """
        if not wait and self._gimbal_control:
            self.command_nowait(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, *self._gimbal_params(tilt_deg))
            return
        if not self._gimbal_control:
            # Gimbal protocol v2: become the primary controller (-2: the sender), once; a manager
            # without control arbitration answers UNSUPPORTED, which is fine.
            await self.command_long(MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1, 0, 0, 0, check=False)
        await self.command_long(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, *self._gimbal_params(tilt_deg))
        self._gimbal_control = True

    # ------------------------------------------------------------------ the flavour's part
    @abc.abstractmethod
    async def wait_healthy(self, timeout_s: float = 60.0) -> None:
        """Return once the vehicle has a position estimate and would accept arming."""

    async def arm(self, timeout_s: float = 60.0) -> None:
        """Arm, retrying once a second what the autopilot refuses for a while after boot."""
        deadline = time.monotonic() + timeout_s
        while True:
            reason = await self._try_arm()
            if reason is None:
                break
            if time.monotonic() > deadline:
                raise AutopilotError(f"autopilot {self._sysid}: arming refused for {timeout_s:.0f} s: {reason}"
                                     + self.recent_status())
            log.info("arming refused (%s); retrying", reason)
            await self.after_vehicle_ms(1000)
        await self.until_state(lambda: self._armed, max(0.0, deadline - time.monotonic()),
                               "arm accepted but the heartbeat does not show armed")

    @abc.abstractmethod
    async def _try_arm(self) -> str | None:
        """One arming attempt: None when accepted, else why not."""

    async def takeoff(self, altitude_m: float, timeout_s: float = 120.0) -> Telemetry:
        """Climb to ``altitude_m`` above home and hover there, ready for :meth:`set_position_ned`.

        Returns the sample at which the altitude was reached (within 0.5 m).
        """
        start = self.latest() or await self.telemetry()
        await self._command_takeoff(float(altitude_m))
        reached = await self.wait_until(lambda s: s.altitude_m >= altitude_m - 0.5, timeout_s,
                                        f"take-off altitude {altitude_m:.1f} m", after_ms=start.time_boot_ms)
        await self._hover_after_takeoff(start, reached, float(altitude_m), timeout_s)
        return reached

    @abc.abstractmethod
    async def _command_takeoff(self, altitude_m: float) -> None:
        """Send the flavour's take-off command."""

    @abc.abstractmethod
    async def _hover_after_takeoff(self, start: Telemetry, reached: Telemetry, altitude_m: float,
                                   timeout_s: float) -> None:
        """Leave the vehicle hovering above ``start`` in the mode that follows position setpoints."""

    @abc.abstractmethod
    async def set_position_ned(self, north_m: float, east_m: float, down_m: float, yaw_deg: float) -> None:
        """Fly to a local NED position (metres from home) and turn to ``yaw_deg`` (NED heading)."""

    async def hold(self) -> Telemetry:
        """Stop where the vehicle is now: its newest position and yaw become the setpoint."""
        now = self.latest() or await self.telemetry()
        yaw = now.yaw_deg if math.isfinite(now.yaw_deg) else 0.0
        await self.set_position_ned(now.north_m, now.east_m, now.down_m, yaw)
        return now

    @abc.abstractmethod
    async def land(self, timeout_s: float = 120.0) -> None:
        """Land where the vehicle is and wait until it is on the ground (or disarmed)."""
