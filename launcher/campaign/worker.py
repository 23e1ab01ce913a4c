"""Preloaded into the local cluster's worker processes (``LocalCluster(preload=[__name__])``): a worker
dies with the runner that started it, even when the runner is killed with SIGKILL and has no chance to
close its cluster. The worker's death in turn stops its mission (``supervisor.die_with_parent``), so that a
runner started again never meets a mission of the old one still writing into its folder. A worker
that closes normally ends its persistent stack first and waits for it (``dask_teardown``)."""

from __future__ import annotations

import signal


def dask_setup(worker) -> None:  # noqa: ARG001 - the preload protocol passes the worker
    from launcher.supervisor import die_with_parent

    die_with_parent(signal.SIGKILL)


def dask_teardown(worker) -> None:  # noqa: ARG001
    from .task import close_stack

    close_stack()
