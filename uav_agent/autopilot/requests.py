"""Requests the vehicle answers: COMMAND_LONG with its COMMAND_ACK, and the parameter protocol
(PARAM_REQUEST_READ / PARAM_SET, answered by PARAM_VALUE), on the link's own messages.

Not MAVSDK's action or param plugins: they repeat a request after 0.5 s of the *wall* clock (on a
loaded machine a lockstep vehicle got a second take-off) and take its answer in on their own threads.
Here a request is sent again only once the vehicle's own clock (``time_boot_ms``) has moved on by
``RETRY_VEHICLE_MS`` without an answer, ``confirmation`` counting the tries as MAVLink asks, and the
answer is taken in like all telemetry. On a real autopilot that clock runs with the wall clock, and
this is MAVLink's ordinary retry.
"""

from __future__ import annotations

import collections
import math
import time
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as mavlink

from .types import AutopilotError, AutopilotTimeout

if TYPE_CHECKING:
    from .link import AutopilotLink
    from .telemetry import TelemetryFeed

# In lockstep a vehicle that stepped a whole second without answering has lost the request, so whether
# it is repeated depends on simulated time only, never on how loaded this machine is.
RETRY_VEHICLE_MS = 1000
RETRY_WALL_S = 1.0         # the same while the vehicle's clock is not known yet
REQUEST_GUARD_WALL_S = 10.0  # wall seconds one try may wait while the vehicle's clock stands still
COMMAND_TRIES = 5
PARAM_TRIES = 3
# For messages. Not from pymavlink's MAV_RESULT table: the one installed lacks CANCELLED (6).
RESULT_NAMES = {mavlink.MAV_RESULT_ACCEPTED: "ACCEPTED",
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                mavlink.MAV_RESULT_DENIED: "DENIED", mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
                mavlink.MAV_RESULT_FAILED: "FAILED", mavlink.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS", 6: "CANCELLED"}


def command_fields(command: int, params) -> dict:
    """COMMAND_LONG's fields for ``command`` and up to 7 params (the rest 0)."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    # MAVLink's "unset" parameter is NaN; JSON has none, and MavlinkDirect reads null as NaN.
    return {"command": command, **{f"param{i + 1}": (v if math.isfinite(v) else None) for i, v in enumerate(p)}}


class Requests:
    """The command and parameter protocols of one link.

    ``link`` sends (``send_message``) and waits (``until_state``, woken by every message it dispatches);
    ``feed`` gives the vehicle's clock, mode and status text; answers from the vehicle arrive through
    :meth:`handlers`. ``in_flight`` is the context each try runs in (the link counts requests there for
    a lockstep caller, ``lockstep.py``); ``own_sysid`` tells our answers from another ground station's."""

    def __init__(self, link: AutopilotLink, feed: TelemetryFeed, *, own_sysid: int,
                 in_flight: Callable[[], AbstractContextManager]):
        self._link, self._feed, self._own_sysid, self._in_flight = link, feed, own_sysid, in_flight
        self._params: dict[str, float] = {}
        self._param_answers: collections.Counter = collections.Counter()   # PARAM_VALUEs heard, by name
        self._acks: collections.Counter = collections.Counter()            # final COMMAND_ACKs, by command
        self._acks_in_progress: collections.Counter = collections.Counter()
        self._ack_results: dict[int, int] = {}

    def handlers(self) -> dict[str, Callable[[int, dict], None]]:
        """The handler of every answer this reads, by MAVLink name: ``handler(compid, fields)``."""
        return {"COMMAND_ACK": self.on_command_ack, "PARAM_VALUE": self.on_param_value}

    def on_command_ack(self, compid: int, f: dict) -> None:
        if compid != mavlink.MAV_COMP_ID_AUTOPILOT1 or int(f.get("target_system", 0)) not in (0, self._own_sysid):
            return   # another component's answer, or an answer to another ground station
        command, result = int(f.get("command", -1)), int(f.get("result", -1))
        if result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._acks_in_progress[command] += 1
            return
        self._ack_results[command] = result
        self._acks[command] += 1

    def on_param_value(self, compid: int, f: dict) -> None:
        if compid != mavlink.MAV_COMP_ID_AUTOPILOT1:
            return
        name = str(f.get("param_id", "")).rstrip("\x00")
        self._params[name] = float(f.get("param_value", math.nan))
        self._param_answers[name] += 1

    def answers_heard(self) -> int:
        """How many answers to requests (COMMAND_ACKs, final or in progress, and PARAM_VALUEs) arrived."""
        return sum(self._acks.values()) + sum(self._acks_in_progress.values()) + sum(self._param_answers.values())

    # ------------------------------------------------------------------ commands
    async def command_long(self, command: int, *params: float, check: bool = True) -> int:
        """COMMAND_LONG with up to 7 params, and its final COMMAND_ACK; returns MAV_RESULT.

        A lost command is repeated on the vehicle's clock (:meth:`_exchange`). With ``check`` a result
        other than ACCEPTED raises :class:`AutopilotError`.
        """
        fields = command_fields(command, params)
        acks, in_progress = self._acks[command], self._acks_in_progress[command]
        said = self._feed.status_mark()   # only what the autopilot says from here on explains the answer
        await self._exchange(
            lambda attempt: self._link.send_message("COMMAND_LONG", {**fields, "confirmation": attempt}),
            lambda: self._acks[command] > acks, f"command {command}", COMMAND_TRIES,
            in_progress=lambda: self._acks_in_progress[command] > in_progress)
        result = self._ack_results[command]
        if check and result != mavlink.MAV_RESULT_ACCEPTED:
            raise AutopilotError(f"autopilot {self._link.sysid}: command {command} {RESULT_NAMES.get(result, result)}"
                                 + self._feed.recent_status(said))
        return result

    def command_nowait(self, command: int, *params: float) -> None:
        """COMMAND_LONG sent once, its ack not waited for: for a command the vehicle has accepted before,
        so that asking for it again costs no round trip (and, in lockstep, no tick of mission time)."""
        self._link.send_message("COMMAND_LONG", {**command_fields(command, params), "confirmation": 0})

    async def set_message_interval(self, message_id: int, rate_hz: float) -> int:
        """Ask for a stream at ``rate_hz`` (per second of the vehicle's clock); 0 stops it. Returns MAV_RESULT."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return await self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us, check=False)

    async def set_mode(self, custom_mode: int, *, main_mode: int | None = None, sub_mode: int = 0,
                       timeout_s: float = 10.0) -> None:
        """DO_SET_MODE and wait (wall clock) until the heartbeat shows ``custom_mode``."""
        p2 = float(main_mode if main_mode is not None else custom_mode)
        await self.command_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2,
                                float(sub_mode))
        await self._link.until_state(lambda: self._feed.custom_mode == custom_mode, timeout_s,
                                     f"mode {custom_mode} accepted but the heartbeat does not show it")

    # ------------------------------------------------------------------ parameters
    async def get_param(self, name: str) -> float:
        """The vehicle's value of parameter ``name`` (PARAM_REQUEST_READ -> PARAM_VALUE)."""
        return await self._param_exchange(name, "PARAM_REQUEST_READ", {"param_id": name, "param_index": -1})

    async def set_param(self, name: str, value: float) -> float:
        """Set a REAL32 parameter (PARAM_SET); returns the value the vehicle echoes."""
        return await self._param_exchange(name, "PARAM_SET", {"param_id": name, "param_value": float(value),
                                                              "param_type": mavlink.MAV_PARAM_TYPE_REAL32})

    async def _param_exchange(self, name: str, message: str, fields: dict) -> float:
        """Send a parameter request and wait for the vehicle's PARAM_VALUE for ``name`` (sent again,
        as MAVLink's parameter protocol does, when no answer comes)."""
        heard = self._param_answers[name]
        await self._exchange(lambda _attempt: self._link.send_message(message, fields),
                             lambda: self._param_answers[name] > heard, f"parameter {name}", PARAM_TRIES)
        return self._params[name]

    # ------------------------------------------------------------------ the vehicle's clock
    async def _exchange(self, send: Callable[[int], None], answered: Callable[[], bool], what: str, tries: int,
                        in_progress: Callable[[], bool] = lambda: False) -> None:
        """Send a request (``send(attempt)``) and wait until ``answered()``, sending it again after
        ``RETRY_VEHICLE_MS`` of the vehicle's clock without an answer (never once ``in_progress()``: the
        vehicle said it is working on it), ``tries`` times in all."""
        said = self._feed.status_mark()
        for attempt in range(tries):
            lost = self.vehicle_timer(RETRY_VEHICLE_MS, RETRY_WALL_S)

            def answered_or_lost() -> bool:
                return answered() or (not in_progress() and lost())

            with self._in_flight():
                try:
                    send(attempt)
                    await self._link.until_state(answered_or_lost, REQUEST_GUARD_WALL_S, f"{what}: no answer")
                except AutopilotTimeout:
                    continue
            if answered():
                return
        raise AutopilotTimeout(f"autopilot {self._link.sysid}: {what} not answered after {tries} tries"
                               + self._feed.recent_status(said))

    def vehicle_timer(self, ms: int, wall_s: float) -> Callable[[], bool]:
        """A check, from now, of whether the vehicle's clock has moved on by ``ms`` (``wall_s`` of the wall
        clock while the vehicle's is not known)."""
        feed = self._feed
        start_ms, start_wall = feed.vehicle_ms, time.monotonic()

        def passed() -> bool:
            if start_ms is None or feed.vehicle_ms is None:
                return time.monotonic() - start_wall >= wall_s
            return feed.vehicle_ms - start_ms >= ms

        return passed

    async def after_vehicle_ms(self, ms: int) -> None:
        """Return once the vehicle's clock has moved on by ``ms`` (the wall clock while it is unknown)."""
        await self._link.until_state(self.vehicle_timer(ms, ms / 1000.0), REQUEST_GUARD_WALL_S + ms / 1000.0,
                                     f"{ms} ms of the vehicle's clock")
