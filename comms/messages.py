"""Typed, versioned messages: one schema each, encoded compactly with msgpack.

Wire form of every message: ``[b"D3", type_code, version, [field values in declaration order]]``.
Positional fields keep a 33-frame batch's overhead to a few bytes per frame; the version says when the
order or meaning of the fields changes (bump it, and keep decoding old versions only if it matters).

Units and frames (flight_sim's conventions): positions ENU metres in the world frame; yaw is the NED
heading in degrees (0 = north, clockwise); gimbal tilt is degrees below the horizon (0..90);
times are seconds on the mission clock (the simulation clock in SITL).

``decode`` never raises on bad input: a malformed, unknown or wrong-version payload is dropped with
one log line and counted in ``DROPPED`` (by reason). ``guarded`` wraps a Zenoh callback so that
neither decoding nor the handler can raise into Zenoh's threads.
"""

from __future__ import annotations

import logging
import threading
import types
import typing
from collections import Counter
from dataclasses import dataclass, field, fields
from typing import Any, Callable, ClassVar

import msgpack

log = logging.getLogger("comms.messages")

MAGIC = b"D3"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

_lock = threading.Lock()
DROPPED: Counter = Counter()
"""Messages dropped since start, by reason (``malformed``, ``unknown-type``, ``wrong-version``,
``handler-error``). Read it for health reports; tests reset it with ``DROPPED.clear()``."""

REGISTRY: dict[int, type["Message"]] = {}


class DecodeError(ValueError):
    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _check(tp: Any, v: Any, where: str) -> Any:
    """Validate and normalise one wire value against its annotation (msgpack gives lists for tuples)."""
    origin = typing.get_origin(tp)
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise DecodeError("malformed", f"{where}: expected float, got {type(v).__name__}")
        return float(v)
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise DecodeError("malformed", f"{where}: expected int, got {type(v).__name__}")
        return v
    if tp in (str, bytes, bool):
        if not isinstance(v, tp):
            raise DecodeError("malformed", f"{where}: expected {tp.__name__}, got {type(v).__name__}")
        return v
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if v is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(a, v, where)
            except DecodeError:
                pass
        raise DecodeError("malformed", f"{where}: {v!r} fits none of {args}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(v, (list, tuple)):
            raise DecodeError("malformed", f"{where}: expected a sequence")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(args[0], x, f"{where}[]") for x in v)
        if len(v) != len(args):
            raise DecodeError("malformed", f"{where}: expected {len(args)} items, got {len(v)}")
        return tuple(_check(a, x, f"{where}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if origin is dict:
        kt, vt = typing.get_args(tp)
        if not isinstance(v, dict):
            raise DecodeError("malformed", f"{where}: expected a map")
        return {_check(kt, k, f"{where} key"): _check(vt, x, f"{where}[{k!r}]") for k, x in v.items()}
    if isinstance(tp, type) and issubclass(tp, Record):
        return tp._from_wire(v, where)
    raise TypeError(f"unsupported field type {tp!r} at {where}")  # a schema bug, not bad input


def _to_wire(v: Any) -> Any:
    if isinstance(v, Record):
        return v._wire_fields()
    if isinstance(v, tuple):
        return [_to_wire(x) for x in v]
    if isinstance(v, dict):
        return {k: _to_wire(x) for k, x in v.items()}
    return v


class Record:
    """A dataclass that travels as a positional list of its fields (nested records included)."""

    _hints: ClassVar[dict[str, Any]]

    @classmethod
    def _field_hints(cls) -> list[tuple[str, Any]]:
        hints = cls.__dict__.get("_hints_cache")
        if hints is None:
            th = typing.get_type_hints(cls, globalns=globals())
            hints = [(f.name, th[f.name]) for f in fields(cls)]
            cls._hints_cache = hints
        return hints

    def _wire_fields(self) -> list:
        return [_to_wire(getattr(self, name)) for name, _ in self._field_hints()]

    @classmethod
    def _from_wire(cls, values: Any, where: str = ""):
        where = where or cls.__name__
        hints = cls._field_hints()
        if not isinstance(values, (list, tuple)) or len(values) != len(hints):
            n = len(values) if isinstance(values, (list, tuple)) else type(values).__name__
            raise DecodeError("malformed", f"{where}: expected {len(hints)} fields, got {n}")
        return cls(**{name: _check(tp, v, f"{where}.{name}") for (name, tp), v in zip(hints, values)})


class Message(Record):
    TYPE: ClassVar[int]
    VERSION: ClassVar[int] = 1

    def encode(self) -> bytes:
        return msgpack.packb([MAGIC, self.TYPE, self.VERSION, self._wire_fields()], use_bin_type=True)


def message(type_code: int, version: int = 1):
    """Register a message class under a wire type code that never changes once released."""
    def wrap(cls):
        cls = dataclass(frozen=True)(cls)
        if type_code in REGISTRY:
            raise ValueError(f"type code {type_code} used by {REGISTRY[type_code].__name__} and {cls.__name__}")
        cls.TYPE, cls.VERSION = type_code, version
        REGISTRY[type_code] = cls
        return cls
    return wrap


def decode_strict(payload: bytes) -> Message:
    """Decode or raise DecodeError; for callers that must tell a bad message apart."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several unrelated types for truncated or garbage input
        raise DecodeError("malformed", f"not msgpack ({type(e).__name__})") from None
    if not (isinstance(obj, list) and len(obj) == 4 and obj[0] == MAGIC):
        raise DecodeError("malformed", "not a D3 message envelope")
    _, code, version, values = obj
    cls = REGISTRY.get(code) if isinstance(code, int) else None
    if cls is None:
        raise DecodeError("unknown-type", f"type code {code!r}")
    if version != cls.VERSION:
        raise DecodeError("wrong-version", f"{cls.__name__} v{version!r}, this build speaks v{cls.VERSION}")
    return cls._from_wire(values)


def drop(reason: str, detail: str, origin: str = "") -> None:
    with _lock:
        DROPPED[reason] += 1
        n = DROPPED[reason]
    log.warning("dropped message%s: %s: %s (%d %s so far)", f" on {origin}" if origin else "", reason, detail,
                n, reason)


def decode(payload: bytes, origin: str = "", expect: type | tuple[type, ...] | None = None) -> Message | None:
    """The message in ``payload``, or None (logged and counted) if it is bad or not of type ``expect``."""
    try:
        msg = decode_strict(bytes(payload))
    except DecodeError as e:
        drop(e.reason, str(e).split(": ", 1)[-1], origin)
        return None
    except Exception as e:  # a validator bug must not take a subscriber down either
        drop("malformed", f"{type(e).__name__}: {e}", origin)
        return None
    if expect is not None and not isinstance(msg, expect):
        drop("unexpected-type", f"{type(msg).__name__} where {expect} was expected", origin)
        return None
    return msg


def guarded(handler: Callable[[Message], None], expect: type | tuple[type, ...] | None = None
            ) -> Callable[[Any], None]:
    """A Zenoh subscriber callback: decode the sample, call ``handler``, let nothing escape."""
    def callback(sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes(), key, expect)
            if msg is not None:
                handler(msg)
        except Exception:
            with _lock:
                DROPPED["handler-error"] += 1
            log.exception("handler for %s raised; message dropped", key)
    return callback


# ---------------------------------------------------------------------------------------------------
# The schemas. Type codes are part of the wire format: add new ones, never reuse one.
# ---------------------------------------------------------------------------------------------------

MISSION_COMMANDS = ("start", "stop", "terminate", "reset")
DECISIONS = ("", "offload", "full", "quantized")


@message(1)
class MotionCommand(Message):
    """RC -> robot: the next motion and gimbal setpoint (the RC action of the paper).

    ``position_m`` is a world ENU target, or an offset (dx east, dy north, dz up) from the robot's
    position when ``position_is_offset``; likewise ``yaw_deg`` is a heading or, with
    ``yaw_is_offset``, a change of heading. ``speed_factor`` multiplies the cruise speed (fv_CFA).
    ``eta_prev`` (the cooperative SCS eta_{k-1}) and ``timestep_prev_s`` (T(k-1)) are the two parts of the
    robot state S_k,r that only the RC knows, as it knew them when it issued the command; None where a
    sender does not know them (the robot then uses its own last SCS and task time).
    """
    robot: int
    timestep: int
    position_m: Vec3
    position_is_offset: bool
    yaw_deg: float
    yaw_is_offset: bool
    gimbal_tilt_deg: float
    speed_factor: float = 1.0
    issued_at_s: float = 0.0
    eta_prev: float | None = None
    timestep_prev_s: float | None = None


@message(2)
class ReadinessReport(Message):
    """Robot -> RC at the end of a timestep: its state S_k,r as the paper defines it, SCS and timings.

    State: pose (``position_m``, ``yaw_deg``, ``gimbal_tilt_deg``), ``cpu_freq_ratio`` = f / f_max,
    ``distance_to_rc_m``, ``bandwidth_hz``, ``rate_bps``, ``prev_scs`` (eta_{k-1}), ``prev_elapsed_s``
    (T(k-1)), as the robot decided with them: the RC's, from the command, where it carried them. Then the
    outcome of step k: ``decision`` (one of DECISIONS), ``scs`` (eta_k,r) and the modelled times of the step
    on the mission clock; ``ready_at_s`` is when the robot became ready.
    ``fire_share_max`` is the largest ground-truth fire share (``Frame.fire_share``) over the window's
    frames, for evaluation only (false positives); None where there was no window (take-off) or no frame.
    ``estimate`` is the robot RFNN's estimate of the reward of the action it executed, for the look-forward
    accuracy (evaluation only); None where no network decided (the heuristic strategies, take-off).
    """
    robot: int
    timestep: int
    position_m: Vec3
    yaw_deg: float
    gimbal_tilt_deg: float
    cpu_freq_ratio: float
    distance_to_rc_m: float
    bandwidth_hz: float
    rate_bps: float
    prev_scs: float
    prev_elapsed_s: float
    decision: str
    scs: float
    motion_s: float
    sensing_s: float
    computation_s: float
    transmission_s: float
    ready_at_s: float
    in_cfa: bool = False
    fire_share_max: float | None = None
    estimate: float | None = None


@message(3)
class Cfa(Message):
    """Call-for-aid broadcast: the sender's position and body rotation at its best confidence."""
    sender: int
    timestep: int
    position_m: Vec3
    yaw_deg: float
    confidence: float
    sent_at_s: float = 0.0


@dataclass(frozen=True)
class Frame(Record):
    """One camera frame as JPEG, with what is known of the instant it was taken.

    ``attitude_deg`` = body (roll, pitch, yaw); ``gimbal_deg`` = (tilt below horizon, pan from the nose);
    ``fire_share`` is the ground-truth share of fire/smoke pixels (from the world, for evaluation only).
    """
    jpeg: bytes
    sim_time_s: float
    position_m: Vec3
    attitude_deg: Vec3
    gimbal_deg: Vec2
    fire_share: float = 0.0


@message(4)
class OffloadBatch(Message):
    """Robot -> RC: one sensing window for remote detection. ``charged_bytes`` is what the channel
    model charges for it (33 x 519 KB by default; 0 charges the encoded size)."""
    robot: int
    timestep: int
    frames: tuple[Frame, ...]
    charged_bytes: int = 0
    sent_at_s: float = 0.0


@message(5)
class DetectionResult(Message):
    """The confidences of one window and its SCS; ``source`` is ``rc`` or ``onboard``."""
    robot: int
    timestep: int
    source: str
    model: str
    confidences: tuple[float, ...]
    scs: float
    computed_at_s: float = 0.0


@message(6)
class MissionControl(Message):
    """Mission lifecycle: ``command`` is one of MISSION_COMMANDS."""
    command: str
    mission: str
    reason: str = ""
    at_s: float = 0.0
    success: bool = False

    def __post_init__(self):
        if self.command not in MISSION_COMMANDS:
            raise DecodeError("malformed", f"mission command {self.command!r} not in {MISSION_COMMANDS}")


@message(7)
class LinkNotice(Message):
    """Radio -> sender: a transfer that could not be delivered (``reason``, e.g. ``no-path``)."""
    seq: int
    dest: str
    topic: str
    reason: str
    at_s: float


@message(8)
class RobotOut(Message):
    """Robot -> RC: this robot leaves the mission, and why (its agent's own words: a crash with what
    the autopilot said, a camera that stopped answering). Sent before its presence token goes, so
    that the RC's summary says why even when nobody watched the agent's process end."""
    robot: int
    reason: str
    at_s: float


@message(20)
class TimeRequest(Message):
    """Participant -> time master: "I have nothing to do before ``until_s``, or before a message if
    ``wake_on_message``". ``epoch`` is the last grant seen, ``sent``/``received`` count the radio
    envelopes it sent and has processed, ``notes`` carry what it sent on other channels (e.g.
    ``{"mavlink_seq": 42}``) so that the master's owner applies it first. ``leave`` withdraws."""
    participant: str
    epoch: int
    until_s: float
    wake_on_message: bool
    sent: int
    received: int
    notes: dict[str, int] = field(default_factory=dict)
    leave: bool = False


@message(21)
class TimeGrant(Message):
    """Time master -> everyone: the mission clock is now ``t_s``. ``delivered`` counts, per node, the
    radio envelopes handed over so far, so a participant knows what it must have seen first."""
    epoch: int
    t_s: float
    delivered: dict[str, int]
    stopped: bool = False


@message(22)
class RadioEnvelope(Message):
    """What travels on ``radio/tx`` and ``radio/rx``: an encoded message with its addressing.

    ``dest`` is a node id or ``*`` (CFA broadcast); ``seq`` numbers a sender's envelopes from 1;
    ``charged_bytes`` (0 = ``len(payload)``) is what the channel model charges."""
    src: str
    dest: str
    seq: int
    topic: str
    payload: bytes
    sent_at_s: float
    timestep: int = 0
    charged_bytes: int = 0
    delivered_at_s: float = 0.0


@message(23)
class TransferRecord(Message):
    """One transfer as the link charged it, published on ``radio/log`` and kept by the link."""
    src: str
    dest: str
    seq: int
    topic: str
    charged_bytes: int
    distance_m: float
    rate_bps: float
    start_s: float
    end_s: float
    delivered: bool
    reason: str = ""
