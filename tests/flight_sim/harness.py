"""An in-process simulation on a free-running thread with a pymavlink client on loopback, so protocol
tests can both speak MAVLink and look inside the vehicle."""

from __future__ import annotations

import contextlib
import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from d3arc.config import Config  # noqa: E402
from flight_sim.sim import Ports, Simulation  # noqa: E402

# PX4's custom modes (px4_custom_mode.h), which pymavlink's dialects do not name: main modes, and the
# sub modes of AUTO and of POSCTL.
PX4_POSCTL, PX4_AUTO, PX4_OFFBOARD = 3, 4, 6
PX4_AUTO_LOITER, PX4_AUTO_MISSION = 3, 4
PX4_POSCTL_ORBIT = 1


@contextlib.contextmanager
def running_sim(world, base_port: int, n: int = 1, speed: float = 4.0, flavour: str = "px4", tlog_dir=None,
                config=None, spawn=None):
    sim = Simulation(config or Config(), n, flavour, world=world,
                     ports=Ports(base_port, base_port + 40, 0, 0), tlog_dir=tlog_dir, spawn=spawn)
    stop = threading.Event()
    errors = []

    def loop():
        try:
            sim.run(speed=speed, should_stop=stop.is_set)
        except BaseException as e:   # surfaced by the test, not swallowed
            errors.append(e)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield sim
    finally:
        stop.set()
        th.join(timeout=10)
        sim.close()
    if errors:
        raise errors[0]


@contextlib.contextmanager
def connected_sim(world, port: int, **kw):
    """``running_sim`` with a pymavlink ``Client`` on its first vehicle's port, once a HEARTBEAT is in."""
    with running_sim(world, port, **kw) as sim:
        c = Client(port)
        try:
            c.wait("HEARTBEAT", 5)
            yield sim, c
        finally:
            c.close()


class Client:
    """pymavlink GCS on udpin:127.0.0.1:<port> (where the vehicle sends)."""

    def __init__(self, port: int, sysid: int = 255, url: str | None = None):
        self.m = mavutil.mavlink_connection(url or f"udpin:127.0.0.1:{port}", source_system=sysid,
                                            source_component=190, dialect="ardupilotmega")
        self.mav = self.m.mav

    def close(self):
        self.m.close()

    def wait(self, mtype, timeout=10.0, cond=lambda m: True, fresh=False):
        if fresh:
            self.drain()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.m.recv_match(type=mtype, blocking=True, timeout=0.2)
            if msg is not None and cond(msg):
                return msg
        raise AssertionError(f"no {mtype} within {timeout} s")

    def command(self, cmd, *params, target=1, timeout=5.0):
        # Drop the backlog first: a client that has not read for a while has a full socket buffer,
        # and the kernel would drop the ack arriving behind it.
        self.drain()
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", timeout, lambda a: a.command == cmd).result

    def set_mode(self, main_mode, sub_mode=0, timeout=5.0):
        """DO_SET_MODE to a custom mode (PX4: main and sub mode); the COMMAND_ACK's result."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main_mode,
                            sub_mode, timeout=timeout)

    def drain(self):
        while self.m.recv_match(blocking=False) is not None:
            pass

    def upload_mission(self, items, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
        """Upload ``items`` (seq, frame, command, param1..4, x, y, z) as a ground station does; the
        MISSION_ACK type (a MAV_MISSION_RESULT: MAV_MISSION_ACCEPTED when it is taken)."""
        self.drain()
        self.mav.mission_count_send(1, 1, len(items), mission_type)
        for _ in items:
            req = self.wait("MISSION_REQUEST_INT", 3)
            seq, frame, cmd, p1, p2, p3, p4, x, y, z = items[req.seq]
            self.mav.mission_item_int_send(1, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z, mission_type)
        return self.wait("MISSION_ACK", 3).type


@contextlib.contextmanager
def streaming(send, period_s: float = 0.05):
    """Call ``send()`` every ``period_s`` wall seconds on a thread while the block runs (a setpoint
    stream, as an offboard client keeps one going)."""
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            send()
            stop.wait(period_s)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join()


def wait_until(fn, timeout: float, what: str = "condition", period: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if fn():
            return True
        time.sleep(period)
    raise AssertionError(f"timed out waiting for {what}")
