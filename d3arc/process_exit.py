"""How a role's process ends once its ``main`` has returned: as the interpreter ends, less its teardown.

The interpreter's own exit does, in order: threading's exit hooks and the join of the non-daemon
threads (comms.session closes its Zenoh sessions there, flushing what was put), the ``atexit``
handlers (logging's flush and ``weakref.finalize`` among them), the standard streams' flush; then it
tears down every imported module and the C++ static objects of the libraries they loaded. That last
part writes nothing anyone reads, and with torch imported it costs 0.5-0.7 s of CPU per process on
the development machine (python -c 'import torch, cv2, zenoh, mavsdk ...': 0.55-0.70 s from its last
line to its exit, 0.04 s with this), and a mission ends five such processes at once on two cores.
A role that ends by an exception still ends the ordinary way (its traceback, status 1).
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from typing import NoReturn


def exit_process(status: int | str | None) -> NoReturn:
    """End this process with ``status`` as ``sys.exit(status)`` from the main thread would, without
    the module teardown (see the module's docstring). A string is printed to stderr and gives 1."""
    if status is None:
        code = 0
    elif isinstance(status, int):
        code = status
    else:
        print(status, file=sys.stderr)
        code = 1
    # The interpreter's own first step at exit (Py_FinalizeEx's wait for thread shutdown): the hooks
    # registered with threading._register_atexit, then the join of every non-daemon thread.
    threading._shutdown()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(code & 0xFF)
