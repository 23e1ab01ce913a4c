"""Preloaded into the local cluster's worker processes (``LocalCluster(preload=[__name__])``): a worker
dies with the runner that started it, even when the runner is killed with SIGKILL and has no chance to
close its cluster. The worker's death in turn stops its mission (``task._die_with_parent``), so that a
runner started again never meets a mission of the old one still writing into its folder. A worker
that closes normally ends its persistent stack first and waits for it (``dask_teardown``)."""

from __future__ import annotations

import ctypes
import signal

PR_SET_PDEATHSIG = 1


def dask_setup(worker) -> None:  # noqa: ARG001 - the preload protocol passes the worker
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


def dask_teardown(worker) -> None:  # noqa: ARG001
    from .task import close_stack

    close_stack()
