"""The autopilot link on its own event-loop thread, called from the agent's (blocking) main thread.

The mission clock's calls block their thread (comms.clock), while MAVSDK's asyncio wrapper needs a
running loop to take telemetry in. So the link lives on a loop in a background thread, where
telemetry keeps arriving (and PX4 setpoints keep streaming) while the agent sits in a clock call,
and the agent calls into it with :meth:`LinkRunner.call`.
"""

from __future__ import annotations

import asyncio
import threading
from typing import Any, Coroutine


# A waiter woken through asyncio.wait_for (event -> inner task -> outer task) needs a few rounds of the
# loop to take its next step, and what it does may wake another: settle runs rounds until nothing is
# ready (each costs microseconds), at least LOOP_TURNS and at most MAX_TURNS.
LOOP_TURNS = 8
MAX_TURNS = 10_000


async def _until_idle(min_turns: int, max_turns: int) -> None:
    loop = asyncio.get_running_loop()
    ready = getattr(loop, "_ready", None)   # CPython's queue of callbacks due in the next round
    for turn in range(max_turns):
        await asyncio.sleep(0)
        if turn + 1 >= min_turns and (ready is None or not ready):
            return


class LinkRunner:
    def __init__(self, name: str = "autopilot-link"):
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self._thread.start()

    def call(self, coro: Coroutine[Any, Any, Any], timeout_s: float | None = None) -> Any:
        """Run ``coro`` on the link's loop and wait (wall clock) for its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def settle(self, turns: int = LOOP_TURNS) -> None:
        """Let the loop run what is ready until nothing is (at least ``turns`` rounds), and return: a
        coroutine woken by what has arrived (a sample, a heartbeat) then has reacted to it, however
        long its chain of wake-ups, before the caller goes on. A fixed number of rounds was not always
        enough: now and then a call reacted a step late (an arm or an OFFBOARD switch 0.1 s later)."""
        self.call(_until_idle(turns, max(turns, MAX_TURNS)), 10.0)

    def call_soon(self, fn, *args) -> None:
        self.loop.call_soon_threadsafe(fn, *args)

    def close(self) -> None:
        if self.loop.is_running():
            self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)
        if not self.loop.is_running():
            self.loop.close()
