"""The autopilot link: :class:`AutopilotLink`, the one interface the agent sees, and what both flavours share.

A facade over one MAVSDK 4.x connection. The link itself connects, takes the vehicle's messages in and
hands each to its handler, and sends; what the messages mean and what is asked of the vehicle live
beside it:

- ``telemetry.py`` (:class:`TelemetryFeed`): the vehicle's state, stamped samples and range readings,
  and the waits for them;
- ``requests.py`` (:class:`Requests`): commands and parameters, repeated on the vehicle's clock;
- ``lockstep.py`` (:class:`LockstepBook`): the counts a caller stepping the vehicle's clock reads.

MAVSDK gives the connection and finds the system; its MavlinkDirect plugin carries the rest, because
MAVSDK's plugins hide it or do it on their own wall-clock timers (telemetry with its ``time_boot_ms``
stamp, DISTANCE_SENSOR, OBSTACLE_DISTANCE, setpoints sent when the vehicle's clock says so, the
command and parameter protocols). On a ``udpin`` URL the link's own socket (``transport.py``) decodes
the messages the link acts on itself (pymavlink) and hands MAVSDK the rest: MavlinkDirect would pass
them on as JSON through two more threads, a cost paid for every message of every lockstep step.

Link-health guards (how long to wait for a heartbeat, an ack, a connection) run on the wall clock;
what the vehicle does (how long a move took) is measured on its own clock, ``time_boot_ms``.
"""

from __future__ import annotations

import abc
import asyncio
import json
import logging
import math
import threading
import time
from typing import Any, Callable

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from pymavlink.dialects.v20 import common as mavlink

from .lockstep import LockstepBook
from .requests import REQUEST_GUARD_WALL_S, RESULT_NAMES, Requests
from .telemetry import Next, TelemetryFeed
from .transport import UdpRawTransport, parse_udpin
from .types import AutopilotError, AutopilotTimeout, NoGimbal, ObstacleRanges, Telemetry

log = logging.getLogger("uav_agent.autopilot")


def _message_ids(*names: str) -> dict[str, int]:
    return {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in names}


# What the link packs itself and hands to its own transport; anything else goes through MavlinkDirect.
MESSAGE_IDS = _message_ids("SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG", "REQUEST_DATA_STREAM",
                           "PARAM_REQUEST_READ", "PARAM_SET")
# What the link takes in, with the ids the transport counts them by.
SUBSCRIBED = _message_ids("HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "ATTITUDE", "LOCAL_POSITION_NED",
                          "DISTANCE_SENSOR", "HOME_POSITION", "EXTENDED_SYS_STATE", "STATUSTEXT",
                          "GIMBAL_DEVICE_ATTITUDE_STATUS", "OBSTACLE_DISTANCE", "PARAM_VALUE", "COMMAND_ACK")
# Telemetry only the link reads (no MAVSDK plugin is used but MavlinkDirect): with the link's own
# transport MAVSDK is not given these at all. It still gets what its core answers or watches
# (HEARTBEAT, COMMAND_ACK, PARAM_VALUE, STATUSTEXT, AUTOPILOT_VERSION, TIMESYNC, and anything unknown).
TELEMETRY_ONLY = frozenset(_message_ids(
    "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT", "MISSION_CURRENT", "VFR_HUD", "DISTANCE_SENSOR", "ALTITUDE", "BATTERY_STATUS",
    "HOME_POSITION", "EXTENDED_SYS_STATE", "GIMBAL_MANAGER_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS",
    "OBSTACLE_DISTANCE").values())
OWN_SYSID, OWN_COMPID = 245, 190   # the link's own MAVLink address
GIMBAL_DISCOVERY_MS = 2000          # the vehicle's clock a gimbal has to show itself in, once healthy
# Gimbal-manager flags: roll and pitch held in the earth frame, so that "tilt below the horizon"
# stays below the horizon while the body pitches to accelerate; yaw follows the body.
GIMBAL_LOCKS = mavlink.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | mavlink.GIMBAL_MANAGER_FLAGS_PITCH_LOCK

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


class AutopilotLink(abc.ABC):
    """One vehicle's autopilot, as the agent sees it. Every method is a coroutine unless noted.

    Lifecycle: ``connect`` -> ``wait_healthy`` -> ``arm`` -> ``takeoff(alt)`` (which leaves the vehicle
    hovering in the mode that follows ``set_position_ned``) -> any number of ``set_position_ned`` /
    ``set_gimbal`` -> ``land`` -> ``close``. See ``uav_agent/autopilot/README.md`` for the contract.
    """

    flavour: str = "abstract"

    def __init__(self, url: str, *, system_id: int | None = None, default_half_fov_deg: float = 30.0,
                 connect_timeout_s: float = 30.0, signing_key: bytes | None = None):
        self.url = url
        # MAVLink 2 signing of everything sent: done by the link's own transport, so udpin only.
        if signing_key is not None and parse_udpin(url) is None:
            raise AutopilotError(f"{url}: MAVLink signing needs a udpin:// URL (the link's own transport)")
        self._signing_key = signing_key
        self.system_id = system_id
        self.connect_timeout_s = connect_timeout_s
        self._mavsdk: Mavsdk | None = None
        self._transport: UdpRawTransport | None = None
        self._system = None
        self._direct: MavlinkDirect | None = None
        self._subscriptions: list[Any] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sysid = 0
        self._packer = mavlink.MAVLink(None, srcSystem=OWN_SYSID, srcComponent=OWN_COMPID)
        # What the receive threads queued for the loop, in arrival order.
        self._incoming: list[tuple[str, int, int, dict | str]] = []
        self._incoming_lock = threading.Lock()
        self._drain_scheduled = False
        self._dispatched = Next()
        self._lockstep = LockstepBook(self, self._incoming_lock, SUBSCRIBED.values())
        self._feed = TelemetryFeed(self, default_half_fov_deg=default_half_fov_deg, waiting=self._lockstep.waiting)
        self._requests = Requests(self, self._feed, own_sysid=OWN_SYSID, in_flight=self._lockstep.request)
        self._handlers = {**self._feed.handlers(), **self._requests.handlers()}
        self._gimbal_control = False
        self._speed_baseline: dict[str, float] | None = None
        # Called by wait_healthy, before arming, with the link (the agent's: home inside its world).
        self.preflight_checks: list[Callable[[AutopilotLink], None]] = []

    # ------------------------------------------------------------------ connection
    async def connect(self) -> None:
        """Open the MAVLink connection and wait (wall clock) for the autopilot's first heartbeat."""
        _route_mavsdk_logging()
        self._loop = asyncio.get_running_loop()
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        udpin = parse_udpin(self.url)
        if udpin is not None:
            # Our own socket under MAVSDK, so that the packets it sends can be counted (lockstep gate).
            self._transport = UdpRawTransport(self._mavsdk._mavsdk, *udpin, signing_key=self._signing_key)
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
        self._lockstep.forget_untaken_input()
        deadline = time.monotonic() + self.connect_timeout_s
        while self._feed.heartbeat_wall == 0.0:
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
        """MavlinkDirect's subscription to ``name`` (URLs without the link's own transport)."""
        def callback(msg: MavlinkMessage, _user_data) -> None:
            # MAVSDK's receive thread: queue the message for the event loop untouched. One wake-up of
            # the loop takes in all that queued meanwhile (a step's worth of telemetry comes in a burst),
            # in arrival order.
            with self._incoming_lock:
                self._incoming.append((name, msg.system_id, msg.component_id, msg.fields_json))
                schedule, self._drain_scheduled = not self._drain_scheduled, True
            if schedule:
                self._loop.call_soon_threadsafe(self._drain)

        self._subscriptions.append(self._direct.subscribe_message(name, callback))

    def _on_decoded(self, messages) -> None:
        # The transport's receive thread, one datagram's subscribed messages (decoded by pymavlink):
        # queued, and counted for the lockstep caller's input_taken_in, in one go.
        heard = self._lockstep.heard
        with self._incoming_lock:
            for name, sysid, compid, msgid, fields in messages:
                if name is not None:
                    self._incoming.append((name, sysid, compid, fields))
                heard[sysid, msgid] += 1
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
        handler = self._handlers.get(name)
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
        said = self._feed.status_mark()
        with self._lockstep.waiting():
            while not condition():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AutopilotTimeout(f"autopilot {self._sysid}: {what} within {timeout_s:.0f} s"
                                           + self.recent_status(said))
                await self.next_message(min(remaining, 1.0))

    async def next_message(self, timeout_s: float) -> None:
        """Wait for the next message the link dispatches (or ``timeout_s`` wall seconds)."""
        try:
            await asyncio.wait_for(self._dispatched.event().wait(), timeout_s)
        except asyncio.TimeoutError:
            pass

    # ------------------------------------------------------------------ outgoing messages
    def send_message(self, name: str, fields: dict) -> None:
        """Send one MAVLink message to the autopilot now.

        With the link's own transport (``udpin``) the message is packed here (pymavlink) and handed to
        the transport at once, which numbers it in the one sequence it keeps for everything it sends
        (and holds it in lockstep until the next time request counts it); through MavlinkDirect it went
        as JSON to MAVSDK's threads and came back as bytes a moment later. Otherwise MavlinkDirect
        queues it and MAVSDK's thread sends it."""
        msgid = MESSAGE_IDS.get(name)
        transport = self._transport
        body = {"target_system": self._sysid, "target_component": mavlink.MAV_COMP_ID_AUTOPILOT1, **fields}
        if transport is not None and msgid is not None:
            self._lockstep.message_started(msgid)
            entry = mavlink.mavlink_map[msgid]
            values = (body.get(f, 0) for f in entry.fieldnames)
            # char[] fields go as bytes; None (JSON's stand-in for MAVLink's unset NaN) as NaN again.
            msg = entry(*(v.encode() if isinstance(v, str) else math.nan if v is None else v for v in values))
            transport.send_packed(msg.pack(self._packer))
            return
        if self._direct is None:
            raise AutopilotError(f"{self.url}: the link is closed; {name} not sent")
        self._direct.send_message(MavlinkMessage(name, OWN_SYSID, OWN_COMPID, self._sysid,
                                                 mavlink.MAV_COMP_ID_AUTOPILOT1, json.dumps(body)))

    # ------------------------------------------------------------------ telemetry (telemetry.py)
    @property
    def sysid(self) -> int:
        return self._sysid

    @property
    def default_half_fov_deg(self) -> float:
        """Half the width a DISTANCE_SENSOR reading stands for when the message does not say."""
        return self._feed.default_half_fov_deg

    @property
    def autopilot_type(self) -> int:
        """MAV_AUTOPILOT of the autopilot's heartbeat; -1 before one came."""
        return self._feed.autopilot_type

    @property
    def armed(self) -> bool:
        return self._feed.armed

    @property
    def custom_mode(self) -> int:
        return self._feed.custom_mode

    @property
    def home(self) -> tuple[float, float, float] | None:
        """Home (the origin of the local NED frame) as (lat deg, lon deg, alt AMSL m), once reported."""
        return self._feed.home

    @property
    def status_texts(self) -> list[str]:
        """The autopilot's latest STATUSTEXT lines (arming refusals and the like)."""
        return self._feed.status_texts

    def status_mark(self) -> int:
        """A mark for :meth:`recent_status`: STATUSTEXT lines from now on come after it."""
        return self._feed.status_mark()

    def recent_status(self, since: int | None = None) -> str:
        """What the autopilot said after the mark ``since`` (without one: in the last second of its
        clock), as " (autopilot said: ...)"; "" when it said nothing."""
        return self._feed.recent_status(since)

    def sensor_healthy(self, bit: int) -> bool:
        """Whether SYS_STATUS says the sensor or check ``bit`` (MAV_SYS_STATUS_SENSOR) is present and healthy."""
        return self._feed.sensor_healthy(bit)

    def seconds_since_heartbeat(self) -> float:
        """Wall-clock seconds since the autopilot's last heartbeat (a link-health figure)."""
        return self._feed.seconds_since_heartbeat()

    def latest(self) -> Telemetry | None:
        """The newest telemetry sample, without waiting (not a method to act on in lockstep)."""
        return self._feed.latest()

    def sample_stamped(self, after_ms: int) -> Telemetry | None:
        """The first sample stamped at or after ``after_ms`` if it has arrived (sync, any thread)."""
        return self._feed.sample_stamped(after_ms)

    async def telemetry(self, after_ms: int | None = None, timeout_s: float = 10.0) -> Telemetry:
        """The first sample stamped at or after ``after_ms``; with None, the next sample to arrive."""
        return await self._feed.telemetry(after_ms, timeout_s)

    async def wait_until(self, predicate: Callable[[Telemetry], bool], timeout_s: float,
                         what: str, after_ms: int | None = None) -> Telemetry:
        """The first sample stamped at or after ``after_ms`` (default: the newest one), in stamp order,
        for which ``predicate`` holds. After an ``await``, pass ``after_ms``."""
        return await self._feed.wait_until(predicate, timeout_s, what, after_ms)

    def obstacle_ranges(self) -> ObstacleRanges:
        """The newest reading of every range sensor heard so far."""
        return self._feed.obstacle_ranges()

    def ranges_stamped(self, after_ms: int) -> ObstacleRanges | None:
        """Ranges whose every reading is stamped at or after ``after_ms`` if they have arrived (sync, any thread)."""
        return self._feed.ranges_stamped(after_ms)

    async def wait_ranges(self, after_ms: int = 0, timeout_s: float = 10.0) -> ObstacleRanges:
        """Ranges whose every reading is stamped at or after ``after_ms``."""
        return await self._feed.wait_ranges(after_ms, timeout_s)

    # ------------------------------------------------------------------ requests (requests.py)
    async def command_long(self, command: int, *params: float, check: bool = True) -> int:
        """COMMAND_LONG with up to 7 params and its final COMMAND_ACK; returns MAV_RESULT (raises
        :class:`AutopilotError` on anything but ACCEPTED with ``check``)."""
        return await self._requests.command_long(command, *params, check=check)

    def command_nowait(self, command: int, *params: float) -> None:
        """COMMAND_LONG sent once without waiting for its ack (for a command accepted before)."""
        self._requests.command_nowait(command, *params)

    async def set_message_interval(self, message_id: int, rate_hz: float) -> int:
        """Ask for a stream at ``rate_hz`` (per second of the vehicle's clock); returns MAV_RESULT."""
        return await self._requests.set_message_interval(message_id, rate_hz)

    async def set_mode(self, custom_mode: int, *, main_mode: int | None = None, sub_mode: int = 0,
                       timeout_s: float = 10.0) -> None:
        """DO_SET_MODE and wait (wall clock) until the heartbeat shows ``custom_mode``."""
        await self._requests.set_mode(custom_mode, main_mode=main_mode, sub_mode=sub_mode, timeout_s=timeout_s)

    async def get_param(self, name: str) -> float:
        """The vehicle's value of parameter ``name``."""
        return await self._requests.get_param(name)

    async def set_param(self, name: str, value: float) -> float:
        """Set a REAL32 parameter; returns the value the vehicle echoes."""
        return await self._requests.set_param(name, value)

    async def after_vehicle_ms(self, ms: int) -> None:
        """Return once the vehicle's clock has moved on by ``ms`` (the wall clock while it is unknown)."""
        await self._requests.after_vehicle_ms(ms)

    def answers_heard(self) -> int:
        """How many answers to requests (COMMAND_ACKs, final or in progress, and PARAM_VALUEs) arrived."""
        return self._requests.answers_heard()

    # ------------------------------------------------------------------ lockstep bookkeeping (lockstep.py)
    @property
    def transport(self) -> UdpRawTransport | None:
        """The link's own UDP transport (udpin URLs), which can hold packets at lockstep boundaries."""
        return self._transport

    @property
    def packets_sent(self) -> int | None:
        """MAVLink packets sent to the vehicle so far (its ``mavlink_seq``), None where not counted."""
        return self._lockstep.packets_sent

    @property
    def requests_answered(self) -> int:
        """How many started requests have ended (answered, or given up)."""
        return self._lockstep.requests_answered

    def requests_unanswered(self) -> bool:
        """Whether a request started is still waiting for the vehicle's answer."""
        return self._lockstep.requests_unanswered()

    @property
    def vehicle_waits_started(self) -> int:
        """Waits begun for something only the vehicle's next messages can bring."""
        return self._lockstep.vehicle_waits_started

    def waiting_for_vehicle(self, since: int) -> bool:
        """Whether a wait begun after the ``since``-th (``vehicle_waits_started``) waits for the vehicle now."""
        return self._lockstep.waiting_for_vehicle(since)

    def messages_on_the_wire(self) -> bool:
        """Whether every message and request this link started has left MAVSDK."""
        return self._lockstep.messages_on_the_wire()

    def requests_on_the_wire(self) -> bool:
        """Whether every request started so far has left MAVSDK."""
        return self._lockstep.requests_on_the_wire()

    def input_taken_in(self) -> bool:
        """Whether everything that reached the link's socket is queued for the loop."""
        return self._lockstep.input_taken_in()

    def wait_input_taken_in(self, timeout_s: float) -> bool:
        """Wait (wall clock) until :meth:`input_taken_in`; False at the timeout."""
        return self._lockstep.wait_input_taken_in(timeout_s)

    def forget_untaken_input(self) -> list[int]:
        """Take the input counts as equal again; returns the ids that were short."""
        return self._lockstep.forget_untaken_input()

    # ------------------------------------------------------------------ for tests that feed messages by hand
    @property
    def _yaw_deg(self) -> float:
        return self._feed.yaw_deg

    @_yaw_deg.setter
    def _yaw_deg(self, value: float) -> None:
        self._feed.yaw_deg = value

    @property
    def _obstacle_pending(self) -> list:
        return self._feed._obstacle_pending

    def _on_obstacle_distance(self, compid: int, f: dict) -> None:
        self._feed.on_obstacle_distance(compid, f)

    # ------------------------------------------------------------------ what both flavours do alike
    # The parameters that cap the speed in the position-following mode, per flavour (see set_speed_factor).
    SPEED_PARAMS: tuple[str, ...] = ()

    async def set_speed_factor(self, factor: float) -> bool:
        """Fly ``factor`` times the autopilot's own speed limits (1 restores them); False if refused.

        In OFFBOARD / GUIDED both autopilots fly position setpoints at their maximum speed parameters,
        not at a DO_CHANGE_SPEED request, so fv_CFA scales those parameters (read once, then restored).
        """
        if not self.SPEED_PARAMS:
            return False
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

    async def _command_arm(self) -> str | None:
        """One COMPONENT_ARM_DISARM(1): None when accepted, else the autopilot's answer."""
        said = self.status_mark()
        result = await self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, check=False)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return None
        return RESULT_NAMES.get(result, str(result)) + self.recent_status(said)

    def _gimbal_params(self, tilt_deg: float) -> tuple[float, ...]:
        tilt = max(0.0, min(90.0, float(tilt_deg)))
        return (-tilt, 0.0, math.nan, math.nan, GIMBAL_LOCKS, 0.0, 0.0)

    async def set_gimbal(self, tilt_deg: float, wait: bool = True) -> None:
        """Gimbal tilt below the horizon, degrees (0 horizon .. 90 down), yaw following the body.

        ``wait=False`` sends it without waiting for the ack once an earlier call has been accepted.
        """
        if not wait and self._gimbal_control:
            self.command_nowait(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, *self._gimbal_params(tilt_deg))
            return
        if not self._gimbal_control:
            # Gimbal protocol v2: become the primary controller (-2: the sender), once; a manager
            # without control arbitration answers UNSUPPORTED, which is fine.
            await self.command_long(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1, 0, 0, 0, check=False)
        await self.command_long(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, *self._gimbal_params(tilt_deg))
        self._gimbal_control = True

    # ------------------------------------------------------------------ before arming
    async def wait_healthy(self, timeout_s: float = 90.0) -> None:
        """Return once the vehicle has a position estimate and would accept arming, and has what the
        mission needs: a gimbal (:class:`NoGimbal` otherwise) and whatever ``preflight_checks`` ask
        (each called with the link; it raises :class:`AutopilotError` to stop before arming)."""
        await self._wait_estimate(timeout_s)
        await self._check_gimbal()
        for check in self.preflight_checks:
            check(self)

    async def _check_gimbal(self) -> None:
        """Gimbal discovery on the messages already streaming: a gimbal sends its attitude
        (GIMBAL_DEVICE_ATTITUDE_STATUS) from boot, long before health, so a vehicle that sent none within
        ``GIMBAL_DISCOVERY_MS`` of its clock has none. Found before arming, never after the take-off."""
        if not self._feed.gimbal_heard:
            waited = self._requests.vehicle_timer(GIMBAL_DISCOVERY_MS, GIMBAL_DISCOVERY_MS / 1000.0)
            await self.until_state(lambda: self._feed.gimbal_heard or waited(),
                                   REQUEST_GUARD_WALL_S + GIMBAL_DISCOVERY_MS / 1000.0, "gimbal discovery")
        if not self._feed.gimbal_heard:
            raise NoGimbal(f"autopilot {self._sysid} has no gimbal: no GIMBAL_DEVICE_ATTITUDE_STATUS within "
                           f"{GIMBAL_DISCOVERY_MS / 1000:.0f} s; the mission needs a camera gimbal")

    # ------------------------------------------------------------------ the flavour's part
    @abc.abstractmethod
    async def _wait_estimate(self, timeout_s: float) -> None:
        """Return once the vehicle has a position estimate and would accept arming."""

    async def arm(self, timeout_s: float = 60.0) -> None:
        """Arm, retrying once a second what the autopilot refuses for a while after boot."""
        deadline = time.monotonic() + timeout_s
        while True:
            reason = await self._try_arm()
            if reason is None:
                break
            if time.monotonic() > deadline:
                # ``reason`` quotes what the autopilot said to the last try
                raise AutopilotError(f"autopilot {self._sysid}: arming refused for {timeout_s:.0f} s: {reason}")
            log.info("arming refused (%s); retrying", reason)
            await self.after_vehicle_ms(1000)
        await self.until_state(lambda: self._feed.armed, max(0.0, deadline - time.monotonic()),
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
