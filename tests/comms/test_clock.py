"""Clock details: timers, physics ticks, real-time pacing, a master that starts after its participants,
and the wall clock."""

import os
import threading
import time

import pytest

from comms.clock import ClockStopped, LockstepClock, WallClock
from comms.keys import Keys
from comms.time_master import TimeMaster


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


def test_a_participant_still_waiting_is_not_sent_the_grants_that_do_not_end_its_request(zenoh_net):
    """Grants go to the participants whose requests they end (clock/grant/<pid>); the clock's progress
    on ``clock`` is shown to everyone only a few times per wall second, and its stop."""
    router, client = zenoh_net
    keys = Keys("targeted")
    master = TimeMaster(router, keys, ["rc", "uav/0"], max_step_s=0.1)
    rc, uav = LockstepClock(client(), keys, "rc"), LockstepClock(client(), keys, "uav/0")
    heard = {"rc": [], "uav/0": [], "progress": []}
    watcher = client()
    subs = [watcher.declare_subscriber(key, lambda sample, into=into: into.append(1))
            for key, into in ((keys.clock_grant("rc"), heard["rc"]), (keys.clock_grant("uav/0"), heard["uav/0"]),
                              (keys.clock(), heard["progress"]))]
    master.start()
    run_threads(lambda: (rc.sleep_until(5.0), rc.close()),
                lambda: ([uav.sleep(0.1) for _ in range(50)], uav.close()))
    epochs = master.epoch
    time.sleep(0.2)
    master.close()
    time.sleep(0.2)
    for sub in subs:
        sub.undeclare()
    assert epochs >= 50
    assert len(heard["uav/0"]) >= 50                 # every grant ended one of its requests
    assert len(heard["rc"]) <= 2                     # the RC asked once, until 5.0 (a resend may repeat it)
    assert 1 <= len(heard["progress"]) < epochs      # progress now and then, and the stop
    assert rc.now() == 5.0 and uav.now() == pytest.approx(5.0)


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


class SlowPuts:
    """The clock's real request publisher, with each put from a thread other than the main one held open
    for a while: it widens the window in which ``close`` (on the main thread) could undeclare the
    publisher under a put still running on the loop's thread."""

    def __init__(self, publisher, hold_s: float):
        self.publisher, self.hold_s = publisher, hold_s

    def put(self, payload):
        if threading.current_thread() is not threading.main_thread():
            time.sleep(self.hold_s)
        self.publisher.put(payload)

    def undeclare(self):
        self.publisher.undeclare()


def test_close_while_another_thread_is_asking_for_time(zenoh_net):
    """The RC's clock being closed while its own loop thread asks for time: the loop gets
    ``ClockStopped`` and ``close`` returns. A publisher undeclared mid-put made zenoh-python raise
    "Already borrowed" in ``close``, and the half-closed clock then hung the test process at exit."""
    router, client = zenoh_net
    keys = Keys("closerace")
    master = TimeMaster(router, keys, ["rc"])
    master.start()
    session = client()
    for i in range(10):
        rc = LockstepClock(session, keys, "rc")
        rc._req_pub = SlowPuts(rc._req_pub, hold_s=0.05)
        outcome = []

        def loop():
            try:
                while True:
                    rc.sleep(0.1)
            except ClockStopped:
                outcome.append("stopped")
            except Exception as e:  # noqa: BLE001 - the assertion below names it
                outcome.append(e)

        t = threading.Thread(target=loop)
        t.start()
        time.sleep(0.011 * i)
        rc.close()
        t.join(10)
        assert outcome == ["stopped"] and not t.is_alive()
        master.add_participant("rc")     # the next round's clock joins afresh
    master.close()


EXIT_WITH_OPEN_SUBSCRIBER = """
import sys, threading
from comms.session import open_client
session = open_client(int(sys.argv[1]))
session.declare_subscriber("exit/test", lambda sample: None)
threading.Thread(target=lambda: threading.Event().wait(), daemon=True).start()
if sys.argv[2] == "crash":
    raise RuntimeError("an agent that crashes must still exit")
"""


@pytest.mark.parametrize("how", ["return", "crash"])
def test_a_process_with_an_open_subscriber_exits(zenoh_net, port, how):
    """zenoh-python keeps a callback subscriber's thread alive until it is undeclared, so a process that
    forgot (or crashed before) closing its session used to hang at exit; ``open_session`` closes it."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-c", EXIT_WITH_OPEN_SUBSCRIBER, str(port), how], cwd=root,
                          env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == (0 if how == "return" else 1), proc.stderr
    assert ("must still exit" in proc.stderr) == (how == "crash")


def test_a_client_started_before_its_router_connects_once_it_is_up(port):
    """Roles may start in any order (``d3arc run`` starts them all at once; by hand, any terminal first):
    a client waits for its router instead of failing."""
    from comms.session import open_client, open_router

    opened = []
    t = threading.Thread(target=lambda: opened.append(open_client(port)))
    t.start()
    time.sleep(1.0)
    assert not opened
    router = open_router(port)
    try:
        t.join(10)
        assert opened and not opened[0].is_closed()
        opened[0].close()
    finally:
        router.close()


def test_a_client_without_a_router_says_where_it_looked(port, monkeypatch):
    import comms.session as session

    monkeypatch.setattr(session, "CLIENT_CONNECT_WAIT_S", 0.3)
    with pytest.raises(ConnectionError, match=rf"no Zenoh router at tcp/127\.0\.0\.1:{port} within 0.3 s"):
        session.open_client(port)
