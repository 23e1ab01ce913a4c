"""The participants' clocks: ``WallClock`` on real hardware, ``LockstepClock`` in SITL.

The ``TimeMaster`` that grants a ``LockstepClock`` its time is ``comms.time_master`` (hosted in flight-sim's
process); a participant (the RC, an agent) needs only this module. The protocol below is the contract
between the two; docs/lockstep.md explains it for users, and how to find out what a held clock waits for.

Every process measures every duration on a ``Clock``: ``now()``, ``sleep_until(t)``, ``sleep(dt)``,
``wait_for(predicate, timeout_s)`` (a radio delivery, or None at the timeout), timers
(``call_at``, ``call_later``, ``call_every``). Timers and radio handlers run *inside* the clock's
blocking calls or, for handlers, on Zenoh's thread while the owner is blocked in one: so a process
that only acts in those calls never races with itself.

Lockstep protocol (time-advance request / grant, as HLA and FMI masters do, and PX4's lockstep):

1. A participant that has nothing to do before time ``u`` (or before a message) sends
   ``TimeRequest(until_s=u, sent=<envelopes it has sent>, received=<deliveries it has processed>,
   notes={...})`` on ``clock/req/<pid>`` and blocks.
2. The master waits until every participant has a standing request, the link shaper holds every
   envelope the requests say were sent, and the owner's ``gate(pid, request)`` accepts each (this is
   where flight-sim checks it has applied the MAVLink command whose sequence number a note carries).
3. It picks ``t = min(every until_s, the earliest due transfer[, now + max_step_s])``, calls
   ``advance(now, t)`` (the simulator steps physics), delivers every transfer due at or before ``t`` and
   sends ``TimeGrant(t, delivered=<count per node>)`` on ``clock/grant/<pid>`` to each participant
   whose request it consumes (below); the others, still waiting, are not woken. Observers (and every
   participant) see the clock's progress on ``clock`` a few times per wall second, and its stop.
4. A participant takes the grant only once its inbox has processed ``delivered[pid]`` envelopes.
   Its request is *consumed* when ``t >= until_s`` or something was delivered to it; then it runs and
   later sends a new request. A request not consumed stays standing on both sides (no reply needed).

Early release (``advance_releasing``): a world made of parts that only their own participant looks at
(flight-sim's vehicles, each seen by its agent alone) may hand out a participant's grant as soon as its
part has reached ``t``, while the other parts still step: every transfer due by ``t`` was sent before
the step and is delivered first, and what a released participant sends meanwhile waits in the shaper
until the step is over (so that it is shaped with every node where ``t`` has it). Nothing a
participant can see differs from the grant at the end; it only arrives sooner.

So simulated time never passes a participant that is still working, a message due at t is in its
receiver's hands before time passes t, and the run depends on simulated time only: a slow CNN on a
loaded machine changes nothing but the wall time. Guards on the health of a link belong on the wall
clock (``time.monotonic``), not on this one.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import threading
import time
from typing import Callable

import zenoh

from .keys import Keys, check_node
from .link import Delivery, Inbox, Radio, _publisher
from .messages import Message, TimeGrant, TimeRequest, guarded
from .session import declare_presence

log = logging.getLogger("comms.clock")

WARN_EVERY_S = 10.0      # wall seconds between "still waiting" lines (the time master's too)
RESEND_AFTER_S = 1.0     # wall seconds before a participant repeats an unanswered request


def _release(*closers: Callable[[], None]) -> None:
    """Run every closer; re-raise the first failure after all have run."""
    first: BaseException | None = None
    for close in closers:
        try:
            close()
        except Exception as e:  # noqa: BLE001 - re-raised below
            first = first or e
    if first is not None:
        raise first


class ClockStopped(RuntimeError):
    """The time master stopped the mission clock (or it was closed) while this process waited on it."""


class Timer:
    __slots__ = ("t", "callback", "period", "cancelled")

    def __init__(self, t: float, callback: Callable[[], None], period: float | None):
        self.t, self.callback, self.period, self.cancelled = t, callback, period, False

    def cancel(self) -> None:
        self.cancelled = True


class Clock:
    """The interface. A clock made with a session also owns the node's ``radio`` and ``inbox``."""

    radio: Radio | None = None
    inbox: Inbox | None = None

    def __init__(self):
        self._timers: list[tuple[float, int, Timer]] = []
        self._tseq = itertools.count()

    # -- to implement --------------------------------------------------------------------------
    def now(self) -> float:
        raise NotImplementedError

    def _wait(self, until: float, wake_on_message: bool) -> None:
        """Block until ``now() >= until`` or something was delivered (either may return early)."""
        raise NotImplementedError

    def _must_sync(self) -> bool:
        return False

    # -- the API ---------------------------------------------------------------------------------
    def sleep_until(self, t: float) -> None:
        self._run(float(t), None, False)

    def sleep(self, dt: float) -> None:
        self.sleep_until(self.now() + max(0.0, float(dt)))

    def wait_for(self, predicate: Callable[[Delivery], bool] | type | None = None,
                 timeout_s: float | None = None, *, until_s: float | None = None) -> Delivery | None:
        """The oldest unread delivery that ``predicate`` accepts (a callable, or a message type), waiting
        up to ``timeout_s`` on this clock (None: for ever), or until the instant ``until_s`` (given as
        an instant, it is the same float in every process); None at the timeout."""
        if self.inbox is None:
            raise RuntimeError("this clock has no inbox: create it with a session and a node id")
        if isinstance(predicate, type):
            kind = predicate
            predicate = lambda d: isinstance(d.msg, kind)  # noqa: E731
        if until_s is not None:
            deadline = float(until_s)
        else:
            deadline = math.inf if timeout_s is None else self.now() + max(0.0, float(timeout_s))
        return self._run(deadline, predicate, True)

    def call_at(self, t: float, callback: Callable[[], None]) -> Timer:
        return self._add_timer(Timer(float(t), callback, None))

    def call_later(self, dt: float, callback: Callable[[], None]) -> Timer:
        return self.call_at(self.now() + float(dt), callback)

    def call_every(self, period_s: float, callback: Callable[[], None], first_s: float | None = None) -> Timer:
        if period_s <= 0:
            raise ValueError("period must be positive")
        t = self.now() + period_s if first_s is None else float(first_s)
        return self._add_timer(Timer(t, callback, float(period_s)))

    def send(self, dest: str, topic: str, msg: Message, **kw) -> int:
        """``self.radio.send``: see ``Radio.send``."""
        if self.radio is None:
            raise RuntimeError("this clock has no radio: create it with a session and a node id")
        return self.radio.send(dest, topic, msg, **kw)

    def on(self, what, handler: Callable[[Delivery], None]) -> None:
        """``self.inbox.on``: call ``handler`` for deliveries of message type ``what``."""
        if self.inbox is None:
            raise RuntimeError("this clock has no inbox: create it with a session and a node id")
        self.inbox.on(what, handler)

    def close(self) -> None:
        _release(*(part.close for part in (self.radio, self.inbox) if part is not None))

    # -- inside ----------------------------------------------------------------------------------
    def _add_timer(self, timer: Timer) -> Timer:
        heapq.heappush(self._timers, (timer.t, next(self._tseq), timer))
        return timer

    def _next_timer(self) -> float:
        while self._timers and self._timers[0][2].cancelled:
            heapq.heappop(self._timers)
        return self._timers[0][0] if self._timers else math.inf

    def _fire_timers(self) -> None:
        now = self.now()
        while self._next_timer() <= now:
            _, _, timer = heapq.heappop(self._timers)
            if timer.period is not None:
                timer.t += timer.period
                self._add_timer(timer)
            timer.callback()

    def _run(self, deadline: float, predicate, want_message: bool) -> Delivery | None:
        while True:
            self._fire_timers()
            if want_message:
                d = self.inbox.take(predicate)
                if d is not None:
                    return d
            if self.now() >= deadline and not self._must_sync():
                return None
            self._wait(min(deadline, self._next_timer()), want_message)


class WallClock(Clock):
    """Real hardware: seconds since the clock was made (monotonic). With a session and a node id it
    also owns a direct-mode radio and inbox (no shaping: the real radio does that)."""

    def __init__(self, session: zenoh.Session | None = None, keys: Keys | None = None, node: str | None = None):
        super().__init__()
        self._t0 = time.monotonic()
        self._cond = threading.Condition()
        if session is not None and node is not None:
            keys = keys or Keys()
            self.inbox = Inbox(session, keys, node, on_arrival=self._arrived, direct=True)
            self.radio = Radio(session, keys, node, self.now, direct=True)

    def now(self) -> float:
        return time.monotonic() - self._t0

    def _arrived(self, _delivery) -> None:
        with self._cond:
            self._cond.notify_all()

    def _wait(self, until: float, wake_on_message: bool) -> None:
        with self._cond:
            left = until - self.now()
            if left > 0:
                self._cond.wait(None if math.isinf(left) else left)


class LockstepClock(Clock):
    """A lockstep participant's clock, granted by a ``TimeMaster`` over Zenoh.

    ``participant`` is the node id (``rc``, ``uav/<i>``); the clock owns the node's ``radio`` (shaped by
    the master's ``LinkShaper``) and ``inbox``. The first blocking call is a barrier: it returns only
    once every participant has joined. ``notes`` travel with every request (``set_note``).
    """

    def __init__(self, session: zenoh.Session, keys: Keys, participant: str):
        super().__init__()
        self.session, self.keys, self.participant = session, keys, check_node(participant)
        self.epoch = 0
        self.notes: dict[str, int] = {}
        self._t = 0.0
        self._stopped = False
        self._grant: TimeGrant | None = None
        self._cond = threading.Condition()
        # A Zenoh publisher may not be undeclared while another thread puts on it (zenoh-python raises
        # "Already borrowed"): every put and the undeclare go under this lock.
        self._pub_lock = threading.Lock()
        self._req_pub = _publisher(session, keys.clock_request(participant))
        # Grants that end our requests, and the clock's progress and stop (shown to everyone).
        self._grant_subs = [session.declare_subscriber(key, guarded(self._on_grant, TimeGrant, key))
                            for key in (keys.clock_grant(participant), keys.clock())]
        self.inbox = Inbox(session, keys, participant, on_arrival=self._arrived, on_time=self._delivery_time)
        self.radio = Radio(session, keys, participant, self.now)
        # The master drops (and names) a participant whose token disappears: a crashed agent must not
        # freeze the mission clock for everyone else.
        self._presence = declare_presence(session, keys.presence(participant))

    def now(self) -> float:
        with self._cond:
            return self._t

    def set_note(self, key: str, value: int) -> None:
        """Say what this participant sent elsewhere (e.g. ``mavlink_seq``) before its next request."""
        self.notes[key] = int(value)

    def _must_sync(self) -> bool:
        return self.epoch == 0

    def _on_grant(self, g: TimeGrant) -> None:
        with self._cond:
            if self._grant is None or g.epoch > self._grant.epoch:
                self._grant = g
            self._cond.notify_all()

    def _delivery_time(self, t: float) -> None:
        # Handlers see the delivery time as now() even if the grant that carries it is still on its way.
        with self._cond:
            self._t = max(self._t, t)

    def _arrived(self, _d: Delivery | None) -> None:
        with self._cond:
            self._cond.notify_all()

    def _request(self, until: float, wake: bool, leave: bool = False) -> TimeRequest:
        req = TimeRequest(participant=self.participant, epoch=self.epoch, until_s=until, wake_on_message=wake,
                          sent=self.radio.sent, received=self.inbox.received, notes=dict(self.notes), leave=leave)
        self._put_request(req, leave)
        return req

    def _put_request(self, req: TimeRequest, leave: bool = False) -> None:
        with self._pub_lock:
            if self._stopped and not leave:
                raise ClockStopped(f"{self.participant}: the clock was closed at {self._t:.6f} s")
            try:
                self._req_pub.put(req.encode())
            except zenoh.ZError as e:
                raise ClockStopped(f"{self.participant}: cannot ask for time ({e})") from e

    def _wait(self, until: float, wake_on_message: bool) -> None:
        req = self._request(until, wake_on_message)
        sent_at = last_warn = time.monotonic()
        with self._cond:
            while True:
                g = self._grant
                if self._stopped or (g is not None and g.stopped and g.epoch > self.epoch):
                    self._stopped = True
                    raise ClockStopped(f"{self.participant}: the mission clock stopped at {self._t:.6f} s")
                if g is not None and g.epoch > self.epoch and self.inbox.received >= g.delivered.get(
                        self.participant, 0):
                    self.epoch = g.epoch
                    self._t = max(self._t, g.t_s)
                    if g.t_s >= until or g.delivered.get(self.participant, 0) > req.received:
                        return
                    continue
                self._cond.wait(RESEND_AFTER_S)
                wall = time.monotonic()
                if wall - sent_at >= RESEND_AFTER_S and not self._stopped:
                    # The master may have started after us and missed the request; it is idempotent.
                    self._put_request(req)
                    sent_at = wall
                if wall - last_warn >= WARN_EVERY_S:
                    log.warning("%s: waiting %.0f s (wall) for a grant past epoch %d (until %.6f)",
                                self.participant, wall - last_warn, self.epoch, until)
                    last_warn = wall

    def close(self) -> None:
        """Leave the lockstep (the master stops waiting for us) and release the Zenoh entities; a thread
        still blocked in this clock gets ``ClockStopped``."""
        with self._cond:
            was_stopped, self._stopped = self._stopped, True
            self._cond.notify_all()
        try:
            if not was_stopped:
                self._request(math.inf, False, leave=True)
        finally:
            # Each release is attempted even if one before it fails, so nothing is left declared.
            # Only the publisher's undeclare goes under its lock: a subscriber's undeclare may wait for a
            # running callback, which may itself wait for a thread that waits for this lock.
            _release(*(sub.undeclare for sub in self._grant_subs), self._undeclare_request_publisher,
                     self._presence.undeclare, super().close)

    def _undeclare_request_publisher(self) -> None:
        with self._pub_lock:
            self._req_pub.undeclare()
