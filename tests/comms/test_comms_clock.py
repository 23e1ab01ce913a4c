"""Clock details: timers, physics ticks, real-time pacing, a master that starts after its participants,
and the wall clock."""

import threading
import time

import pytest

from comms.clock import ClockStopped, LockstepClock, TimeMaster, WallClock
from comms.keys import Keys


def run_threads(*bodies, timeout=20):
    errors = []

    def wrap(fn):
        try:
            fn()
        except Exception as e:  # surfaced below rather than lost in the thread
            errors.append(e)

    threads = [threading.Thread(target=wrap, args=(b,)) for b in bodies]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout)
    assert not errors, errors
    assert not any(t.is_alive() for t in threads)


def test_timers_ticks_and_pacing(zenoh_net):
    router, client = zenoh_net
    keys = Keys("clocktest")
    steps = []
    master = TimeMaster(router, keys, ["rc", "uav/0"], advance=lambda a, b: steps.append((a, b)), max_step_s=0.25,
                        realtime_factor=10.0)
    rc, uav = LockstepClock(client(), keys, "rc"), LockstepClock(client(), keys, "uav/0")
    fired = []
    rc.call_every(0.5, lambda: fired.append(rc.now()), first_s=0.5)
    once = rc.call_at(0.75, lambda: fired.append(("once", rc.now())))
    cancelled = rc.call_at(1.25, lambda: fired.append("cancelled"))
    cancelled.cancel()
    master.start()
    wall0 = time.monotonic()
    run_threads(lambda: (rc.sleep_until(2.0), rc.close()), lambda: (uav.sleep(1.3), uav.sleep(0.7), uav.close()))
    wall = time.monotonic() - wall0
    master.close()
    assert fired == [0.5, ("once", 0.75), 1.0, 1.5, 2.0] and once.t == 0.75
    assert max(b - a for a, b in steps) <= 0.25 + 1e-12 and steps[-1][1] == 2.0
    assert {1.3} <= {round(b, 9) for _, b in steps}   # the uav's wake-up is a step boundary
    assert wall >= 2.0 / 10.0 - 0.02                  # paced at 10x


def test_participants_may_start_before_the_master(zenoh_net):
    router, client = zenoh_net
    keys = Keys("latemaster")
    rc = LockstepClock(client(), keys, "rc")
    done = []
    t = threading.Thread(target=lambda: (rc.sleep_until(1.0), done.append(rc.now())))
    t.start()
    time.sleep(1.2)                 # the first request went nowhere; the clock repeats it
    master = TimeMaster(router, keys, ["rc"])
    master.start()
    t.join(10)
    assert done == [1.0]
    master.stop()
    with pytest.raises(ClockStopped):
        rc.sleep_until(2.0)
    rc.close()
    master.close()


def test_wall_clock_timers_and_sleep():
    clock = WallClock()
    fired = []
    clock.call_later(0.05, lambda: fired.append(clock.now()))
    t0 = clock.now()
    clock.sleep(0.1)
    assert clock.now() - t0 >= 0.1
    assert len(fired) == 1 and fired[0] >= t0 + 0.05
