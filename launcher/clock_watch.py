"""The mission clock, watched from outside: a clock that stopped moving while every role is alive is a
participant that never asks for time again, which only the log of flight-sim's time master names."""

from __future__ import annotations

import time
from pathlib import Path

from launcher.supervisor import read_tail

# Wall seconds without a grant, once the mission clock runs, after which the mission counts as stuck.
STALL_S = 15.0


class ClockWatch:
    """Follows the mission clock's grants (Zenoh ``clock`` key)."""

    def __init__(self, session, keys):
        from comms.messages import TimeGrant, guarded

        self.t: float | None = None
        self.changed_wall = time.monotonic()
        self._sub = session.declare_subscriber(keys.clock(), guarded(self._on_grant, TimeGrant))

    def _on_grant(self, g) -> None:
        if self.t is None or g.t_s > self.t:
            self.t = g.t_s
            self.changed_wall = time.monotonic()

    def stuck_for(self) -> float:
        """Wall seconds since the clock last moved (0 until it has started)."""
        return 0.0 if self.t is None else time.monotonic() - self.changed_wall

    def stalled(self) -> bool:
        return self.stuck_for() > STALL_S

    def close(self) -> None:
        self._sub.undeclare()


def stall_report(watch: ClockWatch, sim_log: Path | None) -> str:
    """What to say of a stalled clock: for how long and at what mission time it stopped, and whom the
    time master waits for (its last "lockstep at ... waiting" warning in flight-sim's log)."""
    why = _waiting_line(sim_log)
    return (f"the mission clock has not moved for {STALL_S:.0f} s (wall) at {watch.t:.3f} s"
            f"{': ' + why if why else ''}")


def _waiting_line(log_path: Path | None) -> str:
    if log_path is None:
        return ""
    lines = [ln for ln in read_tail(log_path).splitlines() if "lockstep at" in ln and "waiting" in ln]
    return lines[-1].split(" WARNING ", 1)[-1] if lines else ""
