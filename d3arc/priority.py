"""Background work that must not delay the lockstep: run it only on CPU time nobody else wants.

In simulation every role shares one machine, and one mission-clock step is a chain of wake-ups across
processes (the grant, each agent's look at its vehicle, its next request, the physics). Work that
only has to be done by a later mission time (an onboard CNN while its modelled computation time
passes, the cameras rendering a window while it is sensed) competed with that chain for the cores:
a woken agent waited for a core behind a CNN's time slice. At SCHED_IDLE such work takes a core only
when every thread of the chain is waiting; when the chain itself waits for the work, the cores are
idle and it runs at full speed. Mission results are unchanged: they depend on mission time only.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger("d3arc.priority")


def run_in_background() -> str:
    """Lower the calling thread (and the threads it starts from now on) to the background: SCHED_IDLE
    where the platform has it, else the lowest nice value. Returns which; never raises."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return "SCHED_IDLE"
    except (AttributeError, OSError) as exc:
        log.debug("no SCHED_IDLE (%s): falling back to nice 19", exc)
    try:
        # Linux keeps a nice value per thread: this one, not the whole process.
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        return "nice 19"
    except (AttributeError, OSError) as exc:
        log.debug("cannot lower the priority: %s", exc)
        return "unchanged"
