"""Zenoh's wall-clock cost in the stack: per offloaded window, and the message rate the bus sustains.

    .venv/bin/python benchmarks/comms_bench.py [--port P] [--windows N] [--frame-bytes B] [--seconds S]

Every part runs in its own OS process (router in this one), on loopback, as in a mission:

1. raw window: a 33-frame OffloadBatch (frames of ``--frame-bytes``, default the nominal 519 KB)
   published by one client, decoded by another; wall time from before encoding to after decoding.
2. lockstep window: the same batch through the whole SITL path (uav radio -> link shaper -> rc inbox,
   with the time grants in between); wall time from ``send`` to the RC's ``wait_for`` returning.
   The simulated transmission time (seconds) costs no wall time: it is skipped by the clock.
3. message rate: ReadinessReports (about 180 B) published back to back for ``--seconds``.
4. grant rate: two lockstep participants that each sleep 1 ms of simulated time in a loop.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import socket
import statistics
import sys
import time

import zenoh

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from d3arc.channel import ChannelModel  # noqa: E402
from comms.clock import ClockStopped, LockstepClock  # noqa: E402
from comms.keys import Keys  # noqa: E402
from comms.link import LinkShaper, fixed_positions  # noqa: E402
from comms.messages import Frame, OffloadBatch, ReadinessReport, decode, guarded  # noqa: E402
from comms.session import open_client, open_router  # noqa: E402
from comms.time_master import TimeMaster  # noqa: E402
from d3arc.config import Config  # noqa: E402

KEYS = Keys("bench")
WINDOW_CHARGE = 33 * 519_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_JPEG: dict[int, bytes] = {}


def batch(frame_bytes: int, stamp: float) -> OffloadBatch:
    jpeg = _JPEG.setdefault(frame_bytes, os.urandom(frame_bytes))  # incompressible, like a JPEG
    frame = Frame(jpeg=jpeg, sim_time_s=0.0, position_m=(1.0, 2.0, 3.0), attitude_deg=(0.0, 0.0, 0.0),
                  gimbal_deg=(30.0, 0.0))
    # The wall stamp rides in sent_at_s: CLOCK_MONOTONIC is one clock for every process on this machine.
    return OffloadBatch(robot=0, timestep=0, frames=(frame,) * 33, charged_bytes=WINDOW_CHARGE, sent_at_s=stamp)


def report(k: int) -> ReadinessReport:
    return ReadinessReport(robot=0, timestep=k, position_m=(1.0, 2.0, 3.0), yaw_deg=0.0, gimbal_tilt_deg=30.0,
                           cpu_freq_ratio=0.5, distance_to_rc_m=100.0, bandwidth_hz=2e7, rate_bps=2e7,
                           prev_scs=0.1, prev_elapsed_s=1.0, decision="offload", scs=0.2, motion_s=1.0,
                           sensing_s=3.0, computation_s=0.0, transmission_s=5.0, ready_at_s=1.0)


# -- raw Zenoh ------------------------------------------------------------------------------------------
def raw_receiver(port, n, q):
    s = open_client(port)
    lat = []
    sub = s.declare_subscriber(KEYS.offload(0), lambda smp: lat.append(
        time.monotonic() - decode(smp.payload.to_bytes()).sent_at_s))
    q.put("ready")
    deadline = time.monotonic() + 30
    while len(lat) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    q.put(lat)
    sub.undeclare()
    s.close()


def raw_sender(port, n, frame_bytes, go):
    s = open_client(port)
    pub = s.declare_publisher(KEYS.offload(0), congestion_control=zenoh.CongestionControl.BLOCK)
    batch(frame_bytes, 0.0)
    go.wait()
    time.sleep(0.3)
    enc = []
    for _ in range(n):
        t0 = time.monotonic()
        data = batch(frame_bytes, t0).encode()
        enc.append(time.monotonic() - t0)
        pub.put(data)
        time.sleep(0.2)  # one window at a time, as a robot sends them
    time.sleep(0.5)
    s.close()


# -- message rate -----------------------------------------------------------------------------------------
def rate_receiver(port, q):
    s = open_client(port)
    count = [0]
    sub = s.declare_subscriber(KEYS.state(0), guarded(lambda m: count.__setitem__(0, count[0] + 1)))
    q.put("ready")
    q.put(("count", _wait_quiet(count)))
    sub.undeclare()
    s.close()


def _wait_quiet(count):
    last, still = -1, 0
    while still < 20:
        time.sleep(0.05)
        still = still + 1 if count[0] == last else 0
        last = count[0]
    return count[0]


def rate_sender(port, seconds, go, q):
    s = open_client(port)
    # BLOCK, as the stack's radio and clock publishers: the rate that arrives, not the rate that is dropped.
    pub = s.declare_publisher(KEYS.state(0), congestion_control=zenoh.CongestionControl.BLOCK)
    payloads = [report(k).encode() for k in range(100)]
    go.wait()
    time.sleep(0.3)
    n, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        pub.put(payloads[n % 100])
        n += 1
    q.put(("sent", n, time.monotonic() - t0))
    time.sleep(0.5)
    s.close()


# -- lockstep -----------------------------------------------------------------------------------------------
def ls_uav(port, n, frame_bytes, q):
    batch(frame_bytes, 0.0)
    s = open_client(port)
    c = LockstepClock(s, KEYS, "uav/0")
    c.sleep_until(0.0)
    for k in range(n):
        c.sleep(1.0)
        c.send("rc", KEYS.offload(0), batch(frame_bytes, time.monotonic()), charged_bytes=WINDOW_CHARGE)
        c.wait_for(ReadinessReport, timeout_s=1e6)  # the RC's ack: one window in flight at a time
    c.close()
    s.close()


def ls_rc(port, n, q):
    s = open_client(port)
    c = LockstepClock(s, KEYS, "rc")
    lat = []
    for k in range(n):
        d = c.wait_for(OffloadBatch, timeout_s=1e6)
        lat.append(time.monotonic() - d.msg.sent_at_s)
        c.send("uav/0", KEYS.state(0), report(k))
    q.put(lat)
    c.close()
    s.close()


def ls_ticker(port, pid, seconds, q):
    s = open_client(port)
    c = LockstepClock(s, KEYS, pid)
    c.sleep_until(0.0)
    n, t0 = 0, time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            c.sleep(0.001)
            n += 1
    except ClockStopped:
        pass
    q.put((pid, n, time.monotonic() - t0, c.now()))
    c.close()
    s.close()


def ms(xs):
    xs = sorted(xs)
    return (f"mean {statistics.mean(xs) * 1e3:7.1f} ms, p50 {xs[len(xs) // 2] * 1e3:7.1f} ms, "
            f"max {xs[-1] * 1e3:7.1f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--port", type=int, default=0, help="router port on 127.0.0.1 (0: a free one)")
    ap.add_argument("--windows", type=int, default=10)
    ap.add_argument("--frame-bytes", type=int, default=519_000)
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args(argv)
    port = args.port or free_port()
    ctx = mp.get_context("spawn")
    router = open_router(port)
    mb = 33 * args.frame_bytes / 1e6
    print(f"router on tcp/127.0.0.1:{port}; window = 33 x {args.frame_bytes} B = {mb:.1f} MB; "
          f"{os.cpu_count()} CPUs")

    # 1. raw window
    q, go = ctx.Queue(), ctx.Event()
    rx = ctx.Process(target=raw_receiver, args=(port, args.windows, q))
    tx = ctx.Process(target=raw_sender, args=(port, args.windows, args.frame_bytes, go))
    rx.start(), tx.start()
    assert q.get(timeout=30) == "ready"
    go.set()
    lat = q.get(timeout=180)
    tx.join(30), rx.join(30)
    t_enc = time.monotonic()
    data = batch(args.frame_bytes, 0.0).encode()
    t_enc = time.monotonic() - t_enc
    t_dec = time.monotonic()
    decode(data)
    t_dec = time.monotonic() - t_dec
    print(f"raw window, encode -> publish -> decoded ({len(lat)} windows): {ms(lat)}  "
          f"[{mb / statistics.median(lat):.0f} MB/s; encode {t_enc * 1e3:.1f} ms, decode {t_dec * 1e3:.1f} ms "
          f"in this process]")

    # 2. lockstep window
    shaper = LinkShaper(router, KEYS, ChannelModel.from_config(Config()),
                        fixed_positions({"rc": (0.0, 0.0, 0.0), "uav/0": (100.0, 0.0, 20.0)}))
    tm = TimeMaster(router, KEYS, ["rc", "uav/0"], shaper=shaper)
    tm.start()
    q = ctx.Queue()
    procs = [ctx.Process(target=ls_uav, args=(port, args.windows, args.frame_bytes, q)),
             ctx.Process(target=ls_rc, args=(port, args.windows, q))]
    [p.start() for p in procs]
    lat = q.get(timeout=180)
    [p.join(30) for p in procs]
    tm.close(), shaper.close()
    sim = [r.end_s - r.start_s for r in shaper.records if r.charged_bytes == WINDOW_CHARGE]
    print(f"lockstep window, send -> RC wait_for returns ({len(lat)} windows): {ms(lat)}  "
          f"[simulated transmission {statistics.mean(sim):.2f} s each, skipped]")

    # 3. message rate
    q, go = ctx.Queue(), ctx.Event()
    rx = ctx.Process(target=rate_receiver, args=(port, q))
    tx = ctx.Process(target=rate_sender, args=(port, args.seconds, go, q))
    rx.start(), tx.start()
    assert q.get(timeout=30) == "ready"
    go.set()
    got = dict((m[0], m[1:]) for m in (q.get(timeout=120), q.get(timeout=120)))
    tx.join(30), rx.join(30)
    sent, secs = got["sent"]
    recv = got["count"][0]
    print(f"message rate, {len(report(0).encode())} B ReadinessReports: sent {sent / secs:,.0f}/s, "
          f"received {recv} of {sent} ({recv / secs:,.0f}/s)")

    # 4. grant rate
    tm = TimeMaster(router, Keys("bench"), ["uav/0", "uav/1"])
    tm.start()
    q = ctx.Queue()
    procs = [ctx.Process(target=ls_ticker, args=(port, p, args.seconds, q)) for p in ("uav/0", "uav/1")]
    [p.start() for p in procs]
    res = [q.get(timeout=60) for _ in procs]
    [p.join(30) for p in procs]
    tm.close()
    grants = tm.epoch
    wall = max(r[2] for r in res)
    print(f"lockstep grants, 2 participants stepping 1 ms: {grants / wall:,.0f} grants/s "
          f"({max(r[3] for r in res) / wall:.2f} simulated s per wall s)")
    router.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
