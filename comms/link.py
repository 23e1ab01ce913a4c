"""The shaped radio link: every message that crosses the radio in the paper crosses the channel model.

Three parts:

- ``Radio`` (every node): ``send(dest, topic, msg)`` wraps the encoded message in a ``RadioEnvelope`` and
  puts it on ``radio/tx/<node>``. In *direct* mode (real hardware, where the real radio does the
  shaping) it puts it straight on the receiver's ``radio/rx/<dest>``.
- ``Inbox`` (every node): subscribes ``radio/rx/<node>``, decodes, runs the handlers, keeps the
  deliveries for ``Clock.wait_for`` and counts them, so that a lockstep clock can tell it has seen
  everything the time master delivered before it moves on.
- ``LinkShaper`` (inside the time master's process, normally flight-sim): holds each envelope for its
  transmission time on the mission clock and hands it to the master, which delivers it at exactly its
  due time and never grants past a due time before delivering.

Shaping rules:

- A robot (``uav/<i>``) has one radio: its transmissions are serialised, each starts when the
  previous one ends (or when sent, if the radio is idle), and lasts ``charged_bytes * 8 / rate``.
- The rate is ``ChannelModel.budget`` at the distance between the sender and the receiver at the
  time the transfer is queued, with the sender's (bandwidth, shadowing) draw for the envelope's
  timestep: the same numbers the robot itself computes for its readiness report.
- Robot-to-robot transfers reuse the sender's draw (the paper only models the robot-to-RC link).
- ``dest="*"`` is a CFA broadcast: one transmission, received by every robot within
  ``cfa_radius_m`` of the sender (at queue time) and always by the RC (which relays, as in the paper);
  its rate is the rate to the farthest of those receivers.
- The RC and the simulator have no rate limit in the paper: their messages are delivered at the
  instant they are sent (still through the master, so still in time order).
- No path (the sender or receiver in outage, or a position unknown): the sender receives a
  ``LinkNotice`` at the time of sending; nothing is silently dropped.
- Every transfer is logged: a ``TransferRecord`` (bytes, distance, rate, start, end) is kept in
  ``LinkShaper.records``, passed to ``on_transfer`` and published on ``radio/log``.
"""

from __future__ import annotations

import collections
import heapq
import logging
import math
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import zenoh

from d3arc.channel import ChannelModel
from .keys import RC, Keys, check_node, uav_index
from .messages import LinkNotice, Message, RadioEnvelope, TransferRecord, decode, drop, guarded

log = logging.getLogger("comms.link")

BROADCAST = "*"
RADIO = "radio"        # the src of notices the link itself sends
ALL = "all"            # the rx key every node also hears in direct mode (broadcasts)
NOTICE_TOPIC = "link/notice"

Position = tuple[float, float, float]


def _publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    # Lockstep correctness needs every radio and clock message to arrive: block instead of dropping.
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


@dataclass(frozen=True)
class Delivery:
    """A message as it reached a node."""
    src: str
    topic: str
    msg: Message
    seq: int
    sent_at_s: float
    delivered_at_s: float


class Radio:
    """A node's transmitter. ``now`` is the mission clock (``Clock.now``)."""

    def __init__(self, session: zenoh.Session, keys: Keys, node: str, now: Callable[[], float],
                 direct: bool = False):
        self.session, self.keys, self.node = session, keys, check_node(node)
        self.now, self.direct = now, direct
        self.sent = 0
        self.timestep = 0
        self._lock = threading.Lock()   # also keeps close() from undeclaring a publisher mid-put
        self._closed = False
        self._tx = None if direct else _publisher(session, keys.radio_tx(node))
        self._direct_pubs: dict[str, zenoh.Publisher] = {}

    def send(self, dest: str, topic: str, msg: Message, *, charged_bytes: int = 0,
             timestep: int | None = None) -> int:
        """Queue ``msg`` for ``dest`` (a node id, or ``"*"`` for a CFA broadcast); returns its seq.

        ``charged_bytes`` is what the channel charges (default: the message's own ``charged_bytes``
        field if it has one, as ``OffloadBatch`` does, else the encoded size); ``timestep`` selects the
        channel draw (default: ``self.timestep``, which the agent sets at each timestep).
        """
        if dest != BROADCAST:
            check_node(dest)
        payload = msg.encode()
        charged_bytes = charged_bytes or getattr(msg, "charged_bytes", 0)
        with self._lock:
            if self._closed:
                raise RuntimeError(f"{self.node}: send({topic!r}) on a closed radio")
            self.sent += 1
            env = RadioEnvelope(src=self.node, dest=dest, seq=self.sent, topic=topic, payload=payload,
                                sent_at_s=float(self.now()),
                                timestep=self.timestep if timestep is None else int(timestep),
                                charged_bytes=int(charged_bytes))
            data = env.encode()
            if self._tx is not None:
                self._tx.put(data)
            else:
                rx = ALL if dest == BROADCAST else dest
                pub = self._direct_pubs.get(rx)
                if pub is None:
                    pub = self._direct_pubs[rx] = _publisher(self.session, self.keys.radio_rx(rx))
                pub.put(data)
            return env.seq

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for p in [self._tx, *self._direct_pubs.values()]:
                if p is not None:
                    p.undeclare()


Handler = Callable[[Delivery], None]


def dispatch(delivery: Delivery, handlers: list[tuple[Any, Handler]], node: str, where: str = "") -> bool:
    """Run the handlers that accept ``delivery``; whether any did (a handled delivery is not queued).
    A handler that raises drops the message (counted under ``where``, the key it came on)."""
    handled = False
    for what, h in handlers:
        if what is None or (isinstance(what, type) and isinstance(delivery.msg, what)) or \
                (not isinstance(what, type) and what(delivery)):
            handled = True
            try:
                h(delivery)
            except Exception as e:
                drop("handler-error", f"{node}: handler for {type(delivery.msg).__name__} raised "
                                      f"{type(e).__name__}: {e}", where, exc_info=True)
    return handled


class Inbox:
    """A node's receiver: decodes envelopes, runs handlers, queues what no handler took, counts them.

    Handlers run on Zenoh's thread, in delivery order; in lockstep that is always while the node's own
    thread is blocked in a clock call, so they never race with it. The clock hooks in twice:
    ``on_time(t)`` before the handlers (so that ``now()`` inside them is the delivery time) and
    ``on_arrival(delivery)`` after (to count it and wake its waiters).
    """

    def __init__(self, session: zenoh.Session, keys: Keys, node: str, on_arrival: Callable[[Delivery | None], None]
                 | None = None, direct: bool = False, maxlen: int = 10_000,
                 on_time: Callable[[float], None] | None = None):
        self.node = check_node(node)
        self.received = 0
        self._handlers: list[tuple[Any, Handler]] = []
        self._queue: collections.deque[Delivery] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._on_arrival, self._on_time = on_arrival, on_time
        self._where = keys.radio_rx(node)
        self._subs = [session.declare_subscriber(self._where, guarded(self._envelope, RadioEnvelope))]
        if direct:
            self._subs.append(session.declare_subscriber(keys.radio_rx(ALL), guarded(self._envelope, RadioEnvelope)))

    def on(self, what: type | Callable[[Delivery], bool] | None, handler: Handler) -> None:
        """Call ``handler`` for each delivery whose message is of type ``what`` (or that ``what`` accepts);
        such deliveries are then not queued for ``take``/``wait_for``."""
        with self._lock:
            self._handlers.append((what, handler))

    def _envelope(self, env: RadioEnvelope) -> None:
        if env.src == self.node and env.dest in (BROADCAST, ALL):
            return  # our own broadcast echoed by the direct-mode rx key
        if env.dest not in (self.node, BROADCAST) or not _is_node(env.src):
            # Neither the shaper nor a direct-mode radio ever puts one here: not counted as received,
            # since the master never counted it as delivered.
            drop("wrong-address", f"{env.src[:40]!r} -> {env.dest[:40]!r} on {self.node}'s key", self._where)
            return
        delivery = None
        try:
            if self._on_time is not None:
                self._on_time(env.delivered_at_s)
            msg = decode(env.payload, self._where)
            if msg is not None:
                delivery = Delivery(env.src, env.topic, msg, env.seq, env.sent_at_s, env.delivered_at_s)
                with self._lock:
                    handlers = list(self._handlers)
                if not dispatch(delivery, handlers, self.node, self._where):
                    with self._lock:
                        if len(self._queue) == self._queue.maxlen:
                            drop("inbox-full", f"{self.node} dropped its oldest unread delivery", self._where)
                        self._queue.append(delivery)
        finally:
            # A bad payload still counts as received: the master counted it as delivered, and a node
            # waiting for the count to catch up must not wait forever.
            with self._lock:
                self.received += 1
            if self._on_arrival is not None:
                self._on_arrival(delivery)

    def take(self, predicate: Callable[[Delivery], bool] | None = None) -> Delivery | None:
        """Remove and return the oldest queued delivery that ``predicate`` accepts."""
        with self._lock:
            for i, d in enumerate(self._queue):
                if predicate is None or predicate(d):
                    del self._queue[i]
                    return d
        return None

    def drain(self) -> list[Delivery]:
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


@dataclass(order=True)
class _Pending:
    due: float
    src: str
    seq: int
    dest: str
    env: RadioEnvelope = field(compare=False)


class LinkShaper:
    """The radio medium, driven by the time master (see the module docstring for the rules).

    ``positions(t)`` returns every node's position (ENU metres) at mission time ``t``: flight-sim knows
    them all, the RC (``"rc"``) sits at the base station. ``model`` gives rates; ``cfa_radius_m``
    defaults to the model's network configuration. ``positions`` is called on Zenoh's thread while
    every participant but the sender is blocked and the master is not advancing, so the world is still.

    ``attach_local(node, handler)`` makes a node of the master's own process (flight-sim's ``sim``):
    its deliveries are handed to ``handler`` on the master's thread before the grant that carries them.

    ``nodes`` (optional) are the mission's nodes: an envelope from a robot outside them is dropped
    (``unknown-robot``), and one whose ``src`` is not the node of its ``radio/tx`` key always is
    (``wrong-sender``), both before they are counted.

    ``hold_arrivals`` / ``release_arrivals`` (the master's early release, comms/clock.py): while the
    world steps, a released participant may already send; its envelopes are counted on arrival but
    shaped only once the step is over and every node is where the present time has it.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, model: ChannelModel,
                 positions: Callable[[float], Mapping[str, Position]],
                 cfa_radius_m: float | None = None,
                 on_transfer: Callable[[TransferRecord], None] | None = None,
                 publish_log: bool = True, keep_records: int = 100_000, nodes: Iterable[str] | None = None):
        self.session, self.keys, self.model = session, keys, model
        self.positions = positions
        self.cfa_radius_m = model.net.cfa_radius_m if cfa_radius_m is None else float(cfa_radius_m)
        self.on_transfer = on_transfer
        self.records: collections.deque[TransferRecord] = collections.deque(maxlen=keep_records)
        self.now = 0.0
        self.delivered: dict[str, int] = collections.defaultdict(int)
        self.received_from: dict[str, int] = collections.defaultdict(int)
        self._outage: set[str] = set()
        self._free_at: dict[str, float] = {}
        self._pending: list[_Pending] = []
        self._held_arrivals: list[RadioEnvelope] | None = None
        # Re-entrant: a local node's handler (flight-sim) may call set_outage from inside deliver_until.
        self._lock = threading.RLock()
        self._arrived = threading.Condition(self._lock)
        self._rx_pubs: dict[str, zenoh.Publisher] = {}
        self._local: dict[str, list[tuple[Any, Handler]]] = {}
        self._log_pub = _publisher(session, keys.radio_log()) if publish_log else None
        self._tx_where = keys.radio_tx_all()
        # An envelope from a robot outside ``nodes`` is refused before it is counted (None: no check).
        self._nodes = None if nodes is None else {check_node(n) for n in nodes}
        self._sub = session.declare_subscriber(self._tx_where, self._on_tx_sample)

    # -- faults ----------------------------------------------------------------------------------
    def set_outage(self, node: str, out: bool = True) -> None:
        """Cut (or restore) every path to and from ``node`` (the link-outage fault)."""
        with self._lock:
            (self._outage.add if out else self._outage.discard)(node)

    def attach_local(self, node: str, handler: Handler, what: type | None = None) -> None:
        with self._lock:
            self._local.setdefault(check_node(node), []).append((what, handler))

    # -- for the time master -----------------------------------------------------------------------
    def has_received(self, node: str, count: int, timeout_s: float = 0.0) -> bool:
        """Whether ``count`` envelopes from ``node`` have reached the shaper (waits up to ``timeout_s``)."""
        with self._arrived:
            return self._arrived.wait_for(lambda: self.received_from[node] >= count, timeout_s)

    def next_due(self) -> float:
        with self._lock:
            return self._pending[0].due if self._pending else math.inf

    def set_now(self, t: float) -> None:
        with self._lock:
            self.now = float(t)

    def hold_arrivals(self) -> None:
        """Shape nothing that arrives from now on until :meth:`release_arrivals`."""
        with self._lock:
            if self._held_arrivals is None:
                self._held_arrivals = []

    def release_arrivals(self) -> None:
        """Shape, in arrival order and at the present time, what arrived since :meth:`hold_arrivals`."""
        with self._lock:
            held, self._held_arrivals = self._held_arrivals or [], None
            for env in held:
                self._shape(env)

    def deliver_until(self, t: float) -> dict[str, int]:
        """Hand over, in (due, sender, seq) order, every transfer due at or before ``t``; returns the
        cumulative delivery count per node."""
        with self._lock:
            due = []
            while self._pending and self._pending[0].due <= t:
                due.append(heapq.heappop(self._pending))
            for p in due:
                if p.dest in self._local:
                    self._hand_local(p.dest, p.env)
                else:
                    self._publish_rx(p.dest, p.env)
            return dict(self.delivered)

    # -- inside -------------------------------------------------------------------------------------
    def _hand_local(self, dest: str, env: RadioEnvelope) -> None:
        where = self.keys.radio_rx(dest)
        msg = decode(env.payload, where)
        if msg is not None:
            dispatch(Delivery(env.src, env.topic, msg, env.seq, env.sent_at_s, env.delivered_at_s),
                     self._local[dest], dest, where)

    def _publish_rx(self, dest: str, env: RadioEnvelope) -> None:
        pub = self._rx_pubs.get(dest)
        if pub is None:
            pub = self._rx_pubs[dest] = _publisher(self.session, self.keys.radio_rx(dest))
        self.delivered[dest] += 1
        pub.put(env.encode())

    def _distance(self, pos: Mapping[str, Position], a: str, b: str) -> float | None:
        pa, pb = pos.get(a), pos.get(b)
        if pa is None or pb is None:
            return None
        return math.dist(pa, pb)

    def _on_tx_sample(self, sample) -> None:
        key = str(sample.key_expr)
        guarded(lambda env: self._on_tx(env, key), RadioEnvelope, self._tx_where)(sample)

    def _on_tx(self, env: RadioEnvelope, key: str | None = None) -> None:
        # Checked before it is counted: a counted envelope makes the master wait for its sender's next.
        if not _is_node(env.src) or (key is not None and key != self.keys.radio_tx(env.src)):
            drop("wrong-sender", f"an envelope from {env.src[:40]!r} on {key[:120]}", self._tx_where)
            return
        robot = uav_index(env.src)
        if robot is not None and self._nodes is not None and env.src not in self._nodes | self._local.keys():
            drop("unknown-robot", f"{env.src} is no robot of this mission", self._tx_where)
            return
        with self._lock:
            self.received_from[env.src] += 1
            if env.seq != self.received_from[env.src]:
                log.warning("envelope %s#%d arrived as number %d: a sender's envelopes were lost or reordered",
                            env.src, env.seq, self.received_from[env.src])
            if self._held_arrivals is not None:
                self._held_arrivals.append(env)
            else:
                self._shape(env)
            self._arrived.notify_all()

    def _shape(self, env: RadioEnvelope) -> None:
        try:
            self._queue(env)
        except Exception:
            log.exception("shaping %s#%d failed; the sender is told", env.src, env.seq)
            self._fail(env, "shaper-error")

    def _queue(self, env: RadioEnvelope) -> None:
        t = self.now
        nbytes = env.charged_bytes or len(env.payload)
        robot = uav_index(env.src)
        if env.src in self._outage:
            return self._fail(env, "no-path: sender in outage")
        if robot is None:
            # The paper charges no time to the RC's (or the simulator's) messages.
            if env.dest in self._outage:
                return self._fail(env, f"no-path to {env.dest}")
            for dest in self._receivers_all(env):
                self._schedule(env, dest, t)
            self._record(env, env.dest, nbytes, 0.0, math.inf, t, t, True)
            return
        pos = self.positions(t)
        if env.dest == BROADCAST:
            receivers = [RC] + sorted(n for n in pos if uav_index(n) is not None and n != env.src
                                      and (d := self._distance(pos, env.src, n)) is not None
                                      and d <= self.cfa_radius_m)
        else:
            receivers = [env.dest]
        reachable, distances = [], []
        for n in receivers:
            d = self._distance(pos, env.src, n)
            if n in self._outage or d is None:
                if env.dest != BROADCAST or n == RC:
                    return self._fail(env, f"no-path to {n}")
                continue
            reachable.append(n)
            distances.append(d)
        dist = max(distances)
        rate = self.model.rate_bps(dist, self.model.draw(robot, env.timestep))
        start = max(t, self._free_at.get(env.src, t))
        end = start + nbytes * 8.0 / rate
        self._free_at[env.src] = end
        for n in reachable:
            self._schedule(env, n, end)
        self._record(env, ",".join(reachable), nbytes, dist, rate, start, end, True)

    def _receivers_all(self, env: RadioEnvelope) -> list[str]:
        if env.dest != BROADCAST:
            return [env.dest]
        return sorted(n for n in {*self.positions(self.now), *self._local} if n != env.src)

    def _schedule(self, env: RadioEnvelope, dest: str, due: float) -> None:
        out = RadioEnvelope(src=env.src, dest=env.dest, seq=env.seq, topic=env.topic, payload=env.payload,
                            sent_at_s=env.sent_at_s, timestep=env.timestep, charged_bytes=env.charged_bytes,
                            delivered_at_s=due)
        heapq.heappush(self._pending, _Pending(due, env.src, env.seq, dest, out))

    def _fail(self, env: RadioEnvelope, reason: str) -> None:
        notice = LinkNotice(seq=env.seq, dest=env.dest, topic=env.topic, reason=reason, at_s=self.now)
        out = RadioEnvelope(src=RADIO, dest=env.src, seq=env.seq, topic=NOTICE_TOPIC, payload=notice.encode(),
                            sent_at_s=self.now, delivered_at_s=self.now)
        heapq.heappush(self._pending, _Pending(self.now, RADIO, env.seq, env.src, out))
        self._record(env, env.dest, env.charged_bytes or len(env.payload), math.nan, 0.0, self.now, self.now,
                     False, reason)
        log.warning("%s#%d to %s (%s) not delivered: %s", env.src, env.seq, env.dest, env.topic, reason)

    def _record(self, env: RadioEnvelope, dest: str, nbytes: int, dist: float, rate: float, start: float,
                end: float, ok: bool, reason: str = "") -> None:
        rec = TransferRecord(src=env.src, dest=dest, seq=env.seq, topic=env.topic, charged_bytes=nbytes,
                             distance_m=dist, rate_bps=rate, start_s=start, end_s=end, delivered=ok,
                             reason=reason)
        self.records.append(rec)
        log.debug("transfer %s#%d -> %s %s: %d B, %.1f m, %.3g bit/s, %.6f..%.6f s", env.src, env.seq, dest,
                  env.topic, nbytes, dist, rate, start, end)
        if self._log_pub is not None:
            self._log_pub.put(rec.encode())
        if self.on_transfer is not None:
            try:
                self.on_transfer(rec)
            except Exception:
                log.exception("on_transfer hook raised")

    def close(self) -> None:
        self._sub.undeclare()
        for p in [*self._rx_pubs.values(), self._log_pub]:
            if p is not None:
                p.undeclare()


def _is_node(node: str) -> bool:
    try:
        check_node(node)
    except ValueError:
        return False
    return True


def fixed_positions(positions: Mapping[str, Iterable[float]]) -> Callable[[float], dict[str, Position]]:
    """A ``positions`` hook for nodes that do not move (tests, benchmarks, a static deployment)."""
    frozen = {n: tuple(float(c) for c in p) for n, p in positions.items()}
    return lambda t: frozen
