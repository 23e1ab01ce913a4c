"""The one clock of the stack: ``WallClock`` on real hardware, ``LockstepClock`` + ``TimeMaster`` in SITL.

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
from typing import Callable, Iterable

import zenoh

from .keys import Keys, check_node
from .link import Delivery, Inbox, LinkShaper, Radio, _publisher
from .messages import Message, TimeGrant, TimeRequest, guarded
from .session import declare_presence, watch_presence

log = logging.getLogger("comms.clock")

WARN_EVERY_S = 10.0      # wall seconds between "still waiting" lines
RESEND_AFTER_S = 1.0     # wall seconds before a participant repeats an unanswered request
PROGRESS_EVERY_S = 0.2   # wall seconds between the grants the master also shows on ``clock``
PRESENCE_GRACE_S = 1.0   # wall seconds a participant's token may be gone before it counts as dead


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
        self._grant_subs = [session.declare_subscriber(key, guarded(self._on_grant, TimeGrant))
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


class TimeMaster:
    """Grants mission time to the lockstep participants; embed it in the simulator's process.

    ``advance(t_from, t_to)`` steps the simulation (called on the master's thread, only while every
    participant is blocked); ``gate(pid, request)`` may hold a step back until the owner has applied
    what ``request.notes`` says the participant sent on another channel; ``shaper`` is the radio medium
    (``LinkShaper``), without it participants cannot send. ``max_step_s`` bounds each grant (a physics
    tick); ``realtime_factor`` paces grants against the wall clock (None: as fast as the work allows).
    ``advance_releasing(t_from, t_to, woken, release)``, in place of ``advance``, steps a world in parts
    (module docstring, early release): ``woken`` are the participants this grant wakes, and the world
    calls ``release(pid)`` once the part ``pid`` sees has reached ``t_to``; whoever it does not release
    gets the grant at the end. Not with ``realtime_factor`` (a paced grant waits for the wall clock).
    A participant whose presence token disappears without leaving (its process died) is dropped with an
    error line and passed to ``on_lost(pid)``; time goes on for the others.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, participants: Iterable[str], *,
                 advance: Callable[[float, float], None] | None = None,
                 shaper: LinkShaper | None = None,
                 gate: Callable[[str, TimeRequest], bool] | None = None,
                 max_step_s: float | None = None, realtime_factor: float | None = None, t0: float = 0.0,
                 on_lost: Callable[[str], None] | None = None,
                 advance_releasing: Callable[[float, float, list[str], Callable[[str], None]], None] | None = None):
        if advance is not None and advance_releasing is not None:
            raise ValueError("TimeMaster: give advance or advance_releasing, not both")
        self.session, self.keys = session, keys
        self.participants = {check_node(p) for p in participants}
        self.advance, self.shaper, self.gate = advance, shaper, gate
        self.advance_releasing = advance_releasing
        self.max_step_s, self.realtime_factor = max_step_s, realtime_factor
        self.t, self.epoch = float(t0), 0
        self.wait_wall_s = 0.0      # wall time spent waiting for the participants' requests (and the gate)
        self._t0, self._wall0 = float(t0), None
        self._requests: dict[str, TimeRequest | None] = {}
        self._min_epoch: dict[str, int] = {}
        self._last_grant: bytes | None = None
        self._grant_pubs: dict[str, zenoh.Publisher] = {}
        self._pub_lock = threading.Lock()           # puts come from the master's and Zenoh's threads
        self._progress_wall = -math.inf
        self._stop = False
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._grant_pub = _publisher(session, keys.clock())
        self._req_sub = session.declare_subscriber(keys.clock_requests(), guarded(self._on_request, TimeRequest))
        self.on_lost = on_lost
        self.lost: list[str] = []
        self._alive: dict[str, bool] = {}
        self._presence_sub = watch_presence(session, keys.all_presence(), self._on_presence)
        if shaper is not None:
            shaper.set_now(self.t)

    def now(self) -> float:
        return self.t

    def add_participant(self, pid: str) -> None:
        """Admit a participant; time will not advance until it has sent a request."""
        with self._cond:
            self.participants.add(check_node(pid))
            self._cond.notify_all()

    def _on_presence(self, key: str, alive: bool) -> None:
        pid = self.keys.node_of(key, "presence")
        with self._cond:
            self._alive[pid] = alive
            if alive or pid not in self.participants:
                return
        # A participant that closes sends its leave and then drops its token; the two travel apart, so
        # only a token still gone a moment later means the process died.
        # A daemon: the grace must not hold a master that is ending (the last participants' tokens go
        # as the mission ends) for another PRESENCE_GRACE_S before its process may exit.
        grace = threading.Timer(PRESENCE_GRACE_S, self._drop_if_gone, args=(pid,))
        grace.daemon = True
        grace.start()

    def _drop_if_gone(self, pid: str) -> None:
        with self._cond:
            if self._stop or self._alive.get(pid, True) or pid not in self.participants:
                return
            # Said before time can go on without it: whoever sees time pass it can read why.
            log.error("participant %s vanished at %.6f s without leaving; time goes on without it", pid, self.t)
            self.participants.discard(pid)
            self._requests.pop(pid, None)
            self.lost.append(pid)
            self._cond.notify_all()
        if self.on_lost is not None:
            self.on_lost(pid)

    def _on_request(self, r: TimeRequest) -> None:
        with self._cond:
            if r.participant not in self.participants:
                if not r.leave:
                    log.warning("time request from %s, which is not a participant; ignored", r.participant)
                return
            if r.leave:
                self.participants.discard(r.participant)
                self._requests.pop(r.participant, None)
                log.info("%s left the lockstep at %.6f s", r.participant, self.t)
            elif r.epoch >= self._min_epoch.get(r.participant, 0):
                self._requests[r.participant] = r
            elif self._last_grant is not None:
                # A request from before its last grant: that grant did not reach it (time cannot have
                # passed since, so it is the newest), or the participant is a new process in an old
                # one's place, which starts from the present. Either way: the newest grant.
                self._send_grant(r.participant, self._last_grant)
            self._cond.notify_all()

    def _ready(self, wall_timeout: float) -> dict[str, TimeRequest] | None:
        """Every participant's standing request once they all have one that may be acted on."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._stop or all(self._requests.get(p) for p in self.participants),
                                       wall_timeout):
                return None
            if self._stop or not self.participants:
                return None  # with nobody left there is no one to grant time to
            reqs = {p: self._requests[p] for p in self.participants}
        for p, r in reqs.items():
            if self.shaper is not None and not self.shaper.has_received(p, r.sent, wall_timeout):
                return None
            if self.gate is not None and not self.gate(p, r):
                time.sleep(min(wall_timeout, 0.0005))
                return None
        return reqs

    def waiting_for(self) -> list[str]:
        """Participants without a standing request (for "still waiting" reports)."""
        with self._cond:
            return sorted(p for p in self.participants if not self._requests.get(p))

    def step(self, wall_timeout_s: float = 0.05) -> bool:
        """One grant if every participant is ready within ``wall_timeout_s``; False otherwise."""
        w0 = time.perf_counter()
        reqs = self._ready(wall_timeout_s)
        self.wait_wall_s += time.perf_counter() - w0
        if reqs is None:
            return False
        t_next = min((r.until_s for r in reqs.values()), default=math.inf)
        if self.shaper is not None:
            t_next = min(t_next, self.shaper.next_due())
        if self.max_step_s is not None:
            t_next = min(t_next, self.t + self.max_step_s)
        if math.isinf(t_next):
            # Everyone waits for a message and none is in flight: only a new request, a leave or stop()
            # can change that (run() reports the stall).
            with self._cond:
                self._cond.wait(wall_timeout_s)
            return False
        t_next = max(t_next, self.t)
        if t_next > self.t and self.advance_releasing is not None and not self.realtime_factor:
            self._step_releasing(reqs, t_next)
            return True
        if t_next > self.t and self.advance is not None:
            self.advance(self.t, t_next)
        elif t_next > self.t and self.advance_releasing is not None:
            self.advance_releasing(self.t, t_next, [], lambda _pid: None)
        if self.realtime_factor:
            if self._wall0 is None:
                self._wall0 = time.monotonic()
            lag = self._wall0 + (t_next - self._t0) / self.realtime_factor - time.monotonic()
            if lag > 0:
                time.sleep(lag)
        self.t = t_next
        grant, ended = self._deliver_and_consume(reqs, t_next)
        for p in ended:
            self._send_grant(p, grant)
        self._show_progress(grant)
        return True

    def _deliver_and_consume(self, reqs: dict[str, TimeRequest], t_next: float) -> tuple[bytes, list[str]]:
        """Deliver what is due by ``t_next``; the grant to ``t_next`` and the participants it wakes (their
        requests consumed: a request that arrives from now on is their next)."""
        delivered: dict[str, int] = {}
        if self.shaper is not None:
            self.shaper.set_now(t_next)
            delivered = self.shaper.deliver_until(t_next)
        with self._cond:
            self.epoch += 1
            grant = TimeGrant(epoch=self.epoch, t_s=t_next, delivered=delivered).encode()
            ended = sorted(p for p, r in reqs.items() if t_next >= r.until_s or delivered.get(p, 0) > r.received)
            for p in ended:
                self._requests[p] = None
                self._min_epoch[p] = self.epoch
            self._last_grant = grant
        return grant, ended

    def _step_releasing(self, reqs: dict[str, TimeRequest], t_next: float) -> None:
        """One grant with early release (module docstring): deliveries first, then the world steps and
        releases the participants whose parts are done; the rest get the grant at the end."""
        t_from = self.t
        if self.shaper is not None:
            self.shaper.hold_arrivals()
        try:
            grant, ended = self._deliver_and_consume(reqs, t_next)
            unsent = set(ended)

            def release(pid: str) -> None:
                if pid in unsent:
                    unsent.discard(pid)
                    self._send_grant(pid, grant)

            self.advance_releasing(t_from, t_next, list(ended), release)
            self.t = t_next
            for p in ended:
                if p in unsent:
                    self._send_grant(p, grant)
        finally:
            if self.shaper is not None:
                self.shaper.release_arrivals()
        self._show_progress(grant)

    def _show_progress(self, grant: bytes) -> None:
        wall = time.monotonic()
        if wall - self._progress_wall >= PROGRESS_EVERY_S:
            self._progress_wall = wall
            self._put(self._grant_pub, grant)

    def _send_grant(self, pid: str, grant: bytes) -> None:
        with self._pub_lock:
            pub = self._grant_pubs.get(pid)
            if pub is None:
                pub = self._grant_pubs[pid] = _publisher(self.session, self.keys.clock_grant(pid))
            pub.put(grant)

    def _put(self, pub, payload: bytes) -> None:
        with self._pub_lock:
            pub.put(payload)

    def run(self, until_s: float = math.inf, wall_timeout_s: float | None = None) -> float:
        """Grant until mission time reaches ``until_s``, every participant has left, ``stop()`` is called,
        or no grant was possible for ``wall_timeout_s`` wall seconds; returns the mission time."""
        last = last_warn = time.monotonic()
        while not self._stop and self.t < until_s:
            with self._cond:
                if not self.participants:
                    break
            if self.step():
                last = last_warn = time.monotonic()
                continue
            wall = time.monotonic()
            if wall_timeout_s is not None and wall - last >= wall_timeout_s:
                log.warning("no grant possible for %.1f s (wall); giving up at %.6f s", wall - last, self.t)
                break
            if wall - last_warn >= WARN_EVERY_S:
                missing = self.waiting_for()
                log.warning("lockstep at %.6f s: %s", self.t,
                            f"waiting for {', '.join(missing)}" if missing else
                            "every participant waits for a message and none is in flight (stalled)")
                last_warn = wall
        return self.t

    def start(self, until_s: float = math.inf) -> threading.Thread:
        """``run`` on a background thread (``advance`` is then called on that thread)."""
        self._thread = threading.Thread(target=self.run, args=(until_s,), name="time-master", daemon=True)
        self._thread.start()
        return self._thread

    def stop(self) -> None:
        """Stop granting; participants blocked in a clock call get ``ClockStopped``."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._put(self._grant_pub, TimeGrant(epoch=self.epoch + 1, t_s=self.t, delivered={}, stopped=True).encode())

    def close(self) -> None:
        if not self._stop:
            self.stop()
        self._req_sub.undeclare()
        self._presence_sub.undeclare()
        with self._pub_lock:
            for pub in (self._grant_pub, *self._grant_pubs.values()):
                pub.undeclare()
            self._grant_pubs.clear()
