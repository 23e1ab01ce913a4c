"""Suite-wide safety: a test process that cannot exit fails fast and says why."""

import faulthandler
import sys

import pytest

EXIT_GRACE_S = 120


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    # After the last test, only interpreter exit is left. A native thread that never ends (a Zenoh
    # callback thread, say) would otherwise hold the process until CI's limit; this prints every
    # thread's stack and exits non-zero instead. It runs on faulthandler's own C thread, which works
    # even when no Python thread can take the GIL.
    faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True, file=sys.__stderr__)
