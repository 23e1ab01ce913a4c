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


# Enough rounds for a waiter woken through asyncio.wait_for (event -> inner task -> outer task) to
# take its next step; each round costs microseconds.
LOOP_TURNS = 8


async def _turns(n: int) -> None:
    for _ in range(n):
        await asyncio.sleep(0)


class LinkRunner:
    def __init__(self, name: str = "autopilot-link"):
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self._thread.start()

    def call(self, coro: Coroutine[Any, Any, Any], timeout_s: float | None = None) -> Any:
        """Run ``coro`` on the link's loop and wait (wall clock) for its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def settle(self, turns: int = LOOP_TURNS) -> None:
        """Let the loop run ``turns`` rounds of what is ready, and return: a coroutine woken by what has
        arrived (a sample, a heartbeat) then reacts to it before the caller goes on."""
        self.call(_turns(turns), 10.0)

    def call_soon(self, fn, *args) -> None:
        self.loop.call_soon_threadsafe(fn, *args)

    def close(self) -> None:
        if self.loop.is_running():
            self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)
        if not self.loop.is_running():
            self.loop.close()
