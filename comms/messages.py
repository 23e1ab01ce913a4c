"""Typed, versioned messages: one schema each, encoded compactly with msgpack.

Wire form of every message: ``[b"D3", type_code, version, [field values in declaration order]]``.
Positional fields keep a 33-frame batch's overhead to a few bytes per frame; the version says when the
order or meaning of the fields changes (bump it, and keep decoding old versions only if it matters).
Fleets of mixed builds: a field is added by appending it with a default, without a version bump; a
reader ignores values past the fields it knows (a newer sender) and gives trailing fields it did not get
their defaults (an older sender), in nested records too.

Units and frames (flight_sim's conventions): positions ENU metres in the world frame; yaw is the NED
heading in degrees (0 = north, clockwise); gimbal tilt is degrees below the horizon (0..90);
times are seconds on the mission clock (the simulation clock in SITL).

``decode`` never raises on bad input: a malformed, unknown, wrong-version, NaN- or infinity-carrying
payload is dropped and counted. Every role rejects what it will not take through ``drop`` (``DROPS``): counted by
kind (the key it came on and what was wrong), logged once per kind and then at most one line per
``DROP_LOG_EVERY_S`` wall seconds per kind, saying how many were dropped since, so that a flood of
hostile messages costs a handful of log lines. ``DROPPED`` keeps the counts by reason alone.
``guarded`` wraps a Zenoh callback so that neither decoding nor the handler can raise into Zenoh's threads.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import types
import typing
from collections import Counter
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, Callable, ClassVar

import msgpack

log = logging.getLogger("comms.messages")

MAGIC = b"D3"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

_lock = threading.Lock()
DROPPED: Counter = Counter()
"""Messages dropped since start, by reason (``malformed``, ``unknown-type``, ``wrong-version``, ``nan``, ``non-finite``,
``unexpected-type``, ``wrong-mission``, ``handler-error``, ...). Tests reset it with ``DROPPED.clear()``;
``DROPS`` has the same drops by kind."""

DROP_LOG_EVERY_S = 10.0   # wall seconds between two log lines of one kind of dropped message
MAX_DROP_KINDS = 200      # kinds kept apart; a flood on ever new keys shares one "(other keys)" kind
MAX_DETAIL_CHARS = 200    # a hostile message's text in a log line


class Drops:
    """Dropped messages by kind, ``"<where>: <reason>"`` (``where``: the key, or key pattern, they came
    on), with log lines rate-limited per kind on the wall clock (``now``): the first of a kind is logged
    with what was wrong, later ones at most once per ``every_s`` with how many were dropped since.
    ``totals_line()`` says the rest at the end, so every drop is in some line or count."""

    def __init__(self, every_s: float = DROP_LOG_EVERY_S, now: Callable[[], float] = time.monotonic,
                 logger: logging.Logger = log):
        self.every_s, self.now, self.log = every_s, now, logger
        self.counts: Counter = Counter()
        self._lock = threading.Lock()
        self._last_line: dict[str, float] = {}
        self._unlogged: Counter = Counter()

    def reject(self, where: str, reason: str, detail: str = "", exc_info: bool = False) -> None:
        with self._lock:
            kind = f"{where}: {reason}" if where else reason
            if kind not in self.counts and len(self.counts) >= MAX_DROP_KINDS:
                kind = f"(other keys): {reason}"
            self.counts[kind] += 1
            total, t = self.counts[kind], self.now()
            last = self._last_line.get(kind)
            if last is not None and t - last < self.every_s:
                self._unlogged[kind] += 1
                return
            self._last_line[kind] = t
            since = self._unlogged.pop(kind, 0) + 1
        detail = detail[:MAX_DETAIL_CHARS]
        if last is None:
            self.log.warning("dropped message on %s: %s: %s (later ones of this kind: a line at most every %g s)",
                             where or "?", reason, detail, self.every_s, exc_info=exc_info)
        else:
            self.log.warning("dropped %d messages on %s: %s in the last %.0f s (%d in all); the latest: %s",
                             since, where or "?", reason, t - last, total, detail)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(sorted(self.counts.items()))

    def totals_line(self) -> str:
        """One line for a process's end: every kind dropped and how many, or that none was."""
        counts = self.snapshot()
        if not counts:
            return "no message dropped"
        return f"{sum(counts.values())} messages dropped: " + ", ".join(f"{k} x{n}" for k, n in counts.items())

    def clear(self) -> None:
        with self._lock:
            self.counts.clear()
            self._last_line.clear()
            self._unlogged.clear()


DROPS = Drops()
"""This process's dropped messages by kind (summary.json's ``dropped_messages`` for the RC)."""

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
    # Fields (floats, tuples of them, nested records) that no sender ever means a NaN or an infinity in:
    # positions, targets, times and confidences a receiver acts on. A message with one is dropped at decode
    # (``non-finite``), before a NaN target reaches an autopilot or a NaN position the RC's planner.
    FINITE: ClassVar[tuple[str, ...]] = ()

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
    def _required_fields(cls) -> int:
        # Dataclass fields with a default all come after those without, so this many lead the list.
        return sum(1 for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING)

    @classmethod
    def _from_wire(cls, values: Any, where: str = ""):
        """Build from a positional list. Mixed fleets: values past the fields this build knows are a
        newer sender's appended fields and are ignored; trailing fields an older sender did not have
        take their defaults. Fewer values than the fields without a default is malformed."""
        where = where or cls.__name__
        hints = cls._field_hints()
        if not isinstance(values, (list, tuple)):
            raise DecodeError("malformed", f"{where}: expected a field list, got {type(values).__name__}")
        if len(values) < cls._required_fields():
            raise DecodeError("malformed", f"{where}: expected at least {cls._required_fields()} of "
                                           f"{len(hints)} fields, got {len(values)}")
        return cls(**{name: _check(tp, v, f"{where}.{name}") for (name, tp), v in zip(hints, values)})


class Message(Record):
    TYPE: ClassVar[int]
    VERSION: ClassVar[int] = 1
    # Fields that may be infinite but never NaN (a message carrying one is dropped as ``nan``): a time
    # request's ``until_s`` is inf for "nothing before a message", and a NaN would compare false with everything.
    NOT_NAN: ClassVar[tuple[str, ...]] = ()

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
    msg = cls._from_wire(values)
    _check_not_nan(msg)
    _check_finite(msg, cls.__name__)
    return msg


def drop(reason: str, detail: str, origin: str = "", exc_info: bool = False) -> None:
    """Count and (rate-limited) log one rejected message; ``origin`` is the key it came on. Every role
    rejects through here: ``reason`` names what was wrong (``wrong-mission``, ``unknown-robot``, ...)."""
    with _lock:
        DROPPED[reason] += 1
    DROPS.reject(origin, reason, detail, exc_info)


def _check_not_nan(msg: "Message") -> None:
    for name in msg.NOT_NAN:
        v = getattr(msg, name)
        if any(isinstance(x, float) and math.isnan(x) for x in (v if isinstance(v, tuple) else (v,))):
            raise DecodeError("nan", f"{type(msg).__name__}.{name} is NaN")


def _check_finite(rec: Record, where: str) -> None:
    """Raise ``non-finite`` (a ValueError naming the field) if a ``FINITE`` field holds a NaN or an infinity."""
    for name in rec.FINITE:
        v = getattr(rec, name)
        for i, x in (enumerate(v) if isinstance(v, tuple) else ((None, v),)):
            # Every message of every handler passes here: the field's name is spelled only when needed.
            if isinstance(x, Record):
                _check_finite(x, f"{where}.{name}" if i is None else f"{where}.{name}[{i}]")
            elif isinstance(x, float) and not math.isfinite(x):
                at = f"{where}.{name}" if i is None else f"{where}.{name}[{i}]"
                raise DecodeError("non-finite", f"{at} is {x}")


def decode(payload: bytes, origin: str = "", expect: type | tuple[type, ...] | None = None) -> Message | None:
    """The message in ``payload``, or None (counted, logged rate-limited) if it is bad or not of type
    ``expect``. ``origin``: the key it came on, which with the reason is the kind it is counted under."""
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


def guarded(handler: Callable[[Message], None], expect: type | tuple[type, ...] | None = None,
            where: str | None = None) -> Callable[[Any], None]:
    """A Zenoh subscriber callback: decode the sample, call ``handler``, let nothing escape.
    ``where`` names the kind of a drop (default: the sample's key); give the pattern a wildcard
    subscriber was declared on, so that a sender cannot make a new kind per key."""
    def callback(sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes(), where or key, expect)
            if msg is not None:
                handler(msg)
        except Exception as e:
            drop("handler-error", f"on {key}: {type(e).__name__}: {e}", where or key, exc_info=True)
    return callback


def of_mission(msg: "MissionControl", mission: str, origin: str) -> bool:
    """Whether ``msg`` is for ``mission``; one for another mission is dropped (``wrong-mission``)."""
    if msg.mission == mission:
        return True
    drop("wrong-mission", f"{msg.command!r} for mission {msg.mission!r}, this is {mission!r}", origin)
    return False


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
    FINITE = ("position_m", "yaw_deg", "gimbal_tilt_deg", "speed_factor", "issued_at_s", "eta_prev",
              "timestep_prev_s")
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
    # All but ``estimate``: the robot's own network output, evaluation only (logged as null if not finite),
    # where refusing the report would stall the RC's timestep on a sender's numerical accident.
    FINITE = ("position_m", "yaw_deg", "gimbal_tilt_deg", "cpu_freq_ratio", "distance_to_rc_m", "bandwidth_hz",
              "rate_bps", "prev_scs", "prev_elapsed_s", "scs", "motion_s", "sensing_s", "computation_s",
              "transmission_s", "ready_at_s", "fire_share_max")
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
    FINITE = ("position_m", "yaw_deg", "confidence", "sent_at_s")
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
    ``fire_share`` is the ground-truth share of fire/smoke pixels (from the world, for evaluation only);
    None where nobody knows it: a real camera (``uav-camera``). Made optional rather than appended so
    that simulated frames keep their bytes; a reader older than that refuses a real camera's frames.
    """
    FINITE = ("sim_time_s", "position_m", "fire_share")   # not attitude, gimbal: a real telemetry's NaN is "unknown"
    jpeg: bytes
    sim_time_s: float
    position_m: Vec3
    attitude_deg: Vec3
    gimbal_deg: Vec2
    fire_share: float | None = 0.0


@message(4)
class OffloadBatch(Message):
    """Robot -> RC: one sensing window for remote detection. ``charged_bytes`` is what the channel
    model charges for it (33 x 519 KB by default; 0 charges the encoded size)."""
    FINITE = ("frames", "sent_at_s")
    robot: int
    timestep: int
    frames: tuple[Frame, ...]
    charged_bytes: int = 0
    sent_at_s: float = 0.0


@message(5)
class DetectionResult(Message):
    """The confidences of one window and its SCS; ``source`` is ``rc`` or ``onboard``."""
    FINITE = ("confidences", "scs", "computed_at_s")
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
    FINITE = ("at_s",)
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
    FINITE = ("at_s",)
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
    FINITE = ("at_s",)
    robot: int
    reason: str
    at_s: float


@message(20)
class TimeRequest(Message):
    """Participant -> time master: "I have nothing to do before ``until_s``, or before a message if
    ``wake_on_message``". ``epoch`` is the last grant seen, ``sent``/``received`` count the radio
    envelopes it sent and has processed, ``notes`` carry what it sent on other channels (e.g.
    ``{"mavlink_seq": 42}``) so that the master's owner applies it first. ``leave`` withdraws."""
    NOT_NAN = ("until_s",)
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
    FINITE = ("t_s",)   # the master never grants inf (it waits instead): a forged one would end time
    epoch: int
    t_s: float
    delivered: dict[str, int]
    stopped: bool = False


@message(22)
class RadioEnvelope(Message):
    """What travels on ``radio/tx`` and ``radio/rx``: an encoded message with its addressing.

    ``dest`` is a node id or ``*`` (CFA broadcast); ``seq`` numbers a sender's envelopes from 1;
    ``charged_bytes`` (0 = ``len(payload)``) is what the channel model charges."""
    FINITE = ("sent_at_s", "delivered_at_s")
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


# ----------------------------------------------------------------------------------------- the frames query
MAX_WINDOW_FRAMES = 1000


@dataclass(frozen=True)
class WindowQuery:
    """The frames query's parameters (``d3arc/<mission>/uav/<i>/frames``; flight-sim and ``uav-camera``
    answer it): ``n`` frames at ``fps`` from ``t0`` on the asker's clock. ``now`` is
    the asker's clock when it asked (optional; flight-sim ignores it): on the wall clock every process
    counts from its own start, and ``uav-camera`` aligns the asker's clock with its own by it."""
    t0: float
    n: int
    fps: float
    now: float | None = None

    def parameters(self) -> str:
        text = f"t0={self.t0:.6f};n={int(self.n)};fps={self.fps:g}"
        return text if self.now is None else f"{text};now={self.now:.6f}"

    @classmethod
    def parse(cls, parameters: str) -> "WindowQuery":
        """``t0=<s>;n=<frames>;fps=<Hz>[;now=<s>]``; ValueError naming what is wrong."""
        vals = dict(part.split("=", 1) for part in parameters.split(";") if "=" in part)
        vals = {k.strip(): v.strip() for k, v in vals.items()}
        try:
            q = cls(float(vals["t0"]), int(vals["n"]), float(vals["fps"]),
                    float(vals["now"]) if "now" in vals else None)
        except KeyError as e:
            raise ValueError(f"missing parameter {e.args[0]!r}: expected t0=<s>;n=<frames>;fps=<Hz>") from None
        except ValueError:
            raise ValueError(f"bad window parameters {parameters!r}: expected t0=<s>;n=<frames>;fps=<Hz>") from None
        if not all(math.isfinite(v) for v in (q.t0, q.fps, 0.0 if q.now is None else q.now)):
            raise ValueError(f"window parameters {parameters!r} are not finite")
        if not 1 <= q.n <= MAX_WINDOW_FRAMES:
            raise ValueError(f"n = {q.n} frames is out of range 1..{MAX_WINDOW_FRAMES}")
        if not 0 < q.fps <= 1000:
            raise ValueError(f"fps = {q.fps} is out of range (0, 1000]")
        return q
