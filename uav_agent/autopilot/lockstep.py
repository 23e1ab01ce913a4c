"""The link's bookkeeping for a caller that steps the vehicle's clock (``motion.Vehicle``,
``motion.NotedClock``, flight_sim/mission_host.py's gate): what the link has started and not yet put on
the wire, what it waits for, and whether all the vehicle sent has been taken in.

In lockstep mission time passes only as the agents ask for it, so an agent asks only once what it sent
has left (the gate counts packets: ``packets_sent``), lets time pass at once for a call that waits on
the vehicle, and takes in a step's messages before it looks at the vehicle again. The waits and requests
are counted on every link (``motion.Vehicle.call`` reads them on any clock); the wire and input checks
need the link's own UDP transport (``transport.py``) and are simply true without one (serial, TCP).
"""

from __future__ import annotations

import collections
import contextlib
import threading
from typing import TYPE_CHECKING, Iterable

if TYPE_CHECKING:
    from .link import AutopilotLink


class LockstepBook:
    """``link`` gives its system id and transport; ``incoming_lock`` is the lock under which the link
    queues what it receives and counts it in :attr:`heard`, so that a message counted is a message queued;
    ``subscribed_ids`` are the message ids the link takes in."""

    def __init__(self, link: AutopilotLink, incoming_lock: threading.Lock, subscribed_ids: Iterable[int]):
        self._link = link
        self._incoming_lock = incoming_lock
        self._subscribed_ids = tuple(subscribed_ids)
        self.requests_started = 0
        self.requests_answered = 0   # started requests that have ended (answered, or given up)
        self.vehicle_waits_started = 0   # waits for what only the vehicle's next messages can bring
        self._vehicle_waits_active = 0
        self._messages_started: collections.Counter = collections.Counter()   # by message id
        # Messages the link took in from its transport, by (system id, message id); under incoming_lock.
        self.heard: collections.Counter = collections.Counter()

    # ------------------------------------------------------------------ what the link waits for
    @contextlib.contextmanager
    def request(self):
        """Around one try of a request (a command or a parameter read/write, answered by the vehicle):
        from just before it is handed to the transport until its answer came or it was given up."""
        self.requests_started += 1
        try:
            yield
        finally:
            self.requests_answered += 1

    def requests_unanswered(self) -> bool:
        """Whether a request started is still waiting for the vehicle's answer."""
        return self.requests_answered < self.requests_started

    @contextlib.contextmanager
    def waiting(self):
        """Around a wait for the vehicle's next messages (a state, a sample)."""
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

    # ------------------------------------------------------------------ what the link sent
    def message_started(self, message_id: int) -> None:
        """A message is about to be handed to the transport (the agent's thread may be asking meanwhile)."""
        self._messages_started[message_id] += 1

    def messages_on_the_wire(self) -> bool:
        """Whether every message and request this link started has left MAVSDK (True without a
        counting transport). A lockstep agent waits for it before it lets time pass."""
        transport = self._link.transport
        if transport is None:
            return True
        handed = transport.handed
        return self.requests_on_the_wire() and all(handed[m] >= n for m, n in self._messages_started.items())

    def requests_on_the_wire(self) -> bool:
        """Whether every request started so far has left MAVSDK (always True without a counting transport)."""
        transport = self._link.transport
        return transport is None or transport.requests_handed >= self.requests_started

    @property
    def packets_sent(self) -> int | None:
        """MAVLink packets sent to the vehicle so far (its ``mavlink_seq``), None where not counted
        (a serial or TCP URL: real hardware, where no lockstep gate waits for them)."""
        transport = self._link.transport
        return transport.packets_sent if transport is not None else None

    # ------------------------------------------------------------------ what the vehicle sent
    def input_taken_in(self) -> bool:
        """Whether every datagram that reached the link's socket has gone through MAVSDK and every
        subscribed message in it is queued for the loop (True without a counting transport, where
        this cannot be known). After that, ``LinkRunner.settle`` lets the loop act on all of it."""
        transport = self._link.transport
        if transport is None:
            return True
        if transport.input_pending():
            return False
        sysid = self._link.sysid
        with self._incoming_lock:
            return all(self.heard[sysid, m] >= transport.received[sysid, m] for m in self._subscribed_ids)

    def wait_input_taken_in(self, timeout_s: float) -> bool:
        """Wait (wall clock) until :meth:`input_taken_in`; False at the timeout."""
        transport = self._link.transport
        return True if transport is None else transport.wait_input(self.input_taken_in, timeout_s)

    def forget_untaken_input(self) -> list[int]:
        """Take the input counts as equal again (after packets MAVSDK dropped, e.g. a bad checksum, so
        that later steps do not wait for them); returns the ids that were short."""
        transport = self._link.transport
        if transport is None:
            return []
        sysid = self._link.sysid
        short = []
        with self._incoming_lock:
            for m in self._subscribed_ids:
                if self.heard[sysid, m] < transport.received[sysid, m]:
                    short.append(m)
                    self.heard[sysid, m] = transport.received[sysid, m]
        return short
