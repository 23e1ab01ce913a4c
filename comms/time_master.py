"""The lockstep time master: grants mission time to every ``LockstepClock`` (``comms.clock``).

One ``TimeMaster`` per mission, embedded in the process that owns the world (flight-sim's
``MissionHost``): it steps the physics (``advance`` or ``advance_releasing``) between grants and moves the
radio medium (``LinkShaper``) to each granted time. The request / grant protocol and early release are
in ``comms.clock``'s docstring, the side every participant sees; the wire messages (``TimeRequest``,
``TimeGrant``) in ``comms.messages``; the keys (``clock/req/<pid>``, ``clock/grant/<pid>``, ``clock``) in
``comms.keys``. docs/lockstep.md explains the whole for users, and what a stalled clock waits for.

Beyond the protocol, the master

- drops a participant whose presence token stays gone for ``PRESENCE_GRACE_S`` without a leave (its
  process died), with an error line, and time goes on for the others; ``add_participant`` takes one
  back (flight-sim does when its token returns);
- answers a request from before a participant's last grant with that grant (a lost grant, or a new
  process in an old one's place);
- says every ``WARN_EVERY_S`` wall seconds without a grant whom it waits for (``waiting_for``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable, Iterable

import zenoh

from .clock import WARN_EVERY_S
from .keys import Keys, check_node
from .link import LinkShaper, _publisher
from .messages import TimeGrant, TimeRequest, drop, guarded
from .session import watch_presence

log = logging.getLogger("comms.time_master")

PROGRESS_EVERY_S = 0.2   # wall seconds between the grants the master also shows on ``clock``
PRESENCE_GRACE_S = 1.0   # wall seconds a participant's token may be gone before it counts as dead


class TimeMaster:
    """Grants mission time to the lockstep participants; embed it in the simulator's process.

    ``advance(t_from, t_to)`` steps the simulation (called on the master's thread, only while every
    participant is blocked); ``gate(pid, request)`` may hold a step back until the owner has applied
    what ``request.notes`` says the participant sent on another channel; ``shaper`` is the radio medium
    (``LinkShaper``), without it participants cannot send. ``max_step_s`` bounds each grant (a physics
    tick); ``realtime_factor`` paces grants against the wall clock (None: as fast as the work allows).
    ``advance_releasing(t_from, t_to, woken, release)``, in place of ``advance``, steps a world in parts
    (``comms.clock``'s docstring, early release): ``woken`` are the participants this grant wakes, and the world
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
        self._req_sub = session.declare_subscriber(keys.clock_requests(), self._on_request_sample)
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

    def _on_request_sample(self, sample) -> None:
        key = str(sample.key_expr)
        guarded(lambda r: self._on_request(r, key), TimeRequest, self.keys.clock_requests())(sample)

    def _on_request(self, r: TimeRequest, key: str | None = None) -> None:
        # A request counts only on its participant's own key, the one an access-control rule can guard.
        if key is not None and key != f"{self.keys.root}/clock/req/{r.participant}":
            drop("wrong-sender", f"a request of {r.participant[:40]!r} on {key[:120]}", self.keys.clock_requests())
            return
        with self._cond:
            if r.participant not in self.participants:
                if not r.leave:
                    drop("not-a-participant", f"time request from {r.participant[:40]!r}; ignored",
                         self.keys.clock_requests())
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
        """One grant with early release (``comms.clock``'s docstring): deliveries first, then the world steps and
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
