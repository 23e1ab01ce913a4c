"""One process of the three-process lockstep test (test_lockstep.py): ``master``, ``uav`` or ``rc``.

    python lockstep_actor.py ROLE ZENOH_PORT UDP_PORT OUT_JSON SLOW

master: router + TimeMaster + LinkShaper + a toy vehicle whose velocity comes over a UDP socket (the
        "MAVLink" channel, with no order against Zenoh); its gate holds each step until the command the
        uav's time request names has been applied. SLOW delays applying those commands in wall time.
uav:    takes a motion command, sends it over UDP, "flies" 2 s, reports readiness and offloads a
        33-frame window every other step; SLOW sleeps in wall time before each report (a slow CNN).
rc:     commands the uav, waits for its reports and windows, ticks a 1 s timer.
Each writes what it saw, stamped with simulated time, to OUT_JSON.
"""

import json
import socket
import sys
import threading
import time

from d3arc.channel import ChannelModel
from comms.clock import LockstepClock
from comms.keys import Keys
from comms.link import LinkShaper
from comms.messages import Frame, MotionCommand, OffloadBatch, ReadinessReport
from comms.session import open_client, open_router
from comms.time_master import TimeMaster
from d3arc.config import Config

STEPS = 6
WINDOW = 33 * 519_000
KEYS = Keys("lockstep")


def master(port, udp_port, out, slow):
    session = open_router(port)
    state = {"x": 40.0, "v": 0.0, "applied": 0}
    lock = threading.Lock()
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", udp_port))

    def autopilot():
        while True:
            data, _ = udp.recvfrom(64)
            if data == b"quit":
                return
            seq, v = data.decode().split(",")
            if slow:
                time.sleep(0.05)  # the other channel lags behind Zenoh in wall time
            with lock:
                state["v"], state["applied"] = float(v), int(seq)

    threading.Thread(target=autopilot, daemon=True).start()
    trace = []

    def advance(t0, t1):
        with lock:
            state["x"] += state["v"] * (t1 - t0)
            trace.append([t0, t1, state["x"]])

    def gate(pid, req):
        with lock:
            return state["applied"] >= req.notes.get("mavlink_seq", 0)

    def positions(t):
        with lock:
            return {"rc": (0.0, 0.0, 0.0), "uav/0": (state["x"], 0.0, 20.0)}

    shaper = LinkShaper(session, KEYS, ChannelModel.from_config(Config()), positions)
    tm = TimeMaster(session, KEYS, ["rc", "uav/0"], advance=advance, gate=gate, shaper=shaper, max_step_s=0.5)
    print("ready", flush=True)
    tm.run(wall_timeout_s=20.0)
    records = [[r.src, r.dest, r.topic, r.charged_bytes, r.distance_m, r.rate_bps, r.start_s, r.end_s]
               for r in shaper.records]
    json.dump({"trace": trace, "records": records, "t_end": tm.t}, open(out, "w"))
    tm.close(), shaper.close(), udp.close(), session.close()


def uav(port, udp_port, out, slow):
    session = open_client(port)
    clock = LockstepClock(session, KEYS, "uav/0")
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    log = []
    frame = Frame(jpeg=b"\xff\xd8" + bytes(2000) + b"\xff\xd9", sim_time_s=0.0, position_m=(0.0, 0.0, 20.0),
                  attitude_deg=(0.0, 0.0, 0.0), gimbal_deg=(30.0, 0.0))
    for k in range(STEPS):
        cmd = clock.wait_for(lambda d: isinstance(d.msg, MotionCommand) and d.msg.timestep == k, timeout_s=60.0)
        log.append(["cmd", k, clock.now(), cmd.msg.speed_factor])
        udp.sendto(f"{k + 1},{5.0 * cmd.msg.speed_factor}".encode(), ("127.0.0.1", udp_port))
        clock.set_note("mavlink_seq", k + 1)
        clock.radio.timestep = k
        clock.sleep(2.0)
        if slow:
            time.sleep(0.15)
        log.append(["report", k, clock.now()])
        clock.send("rc", KEYS.state(0), ReadinessReport(
            robot=0, timestep=k, position_m=(0.0, 0.0, 20.0), yaw_deg=0.0, gimbal_tilt_deg=30.0, cpu_freq_ratio=0.5,
            distance_to_rc_m=0.0, bandwidth_hz=0.0, rate_bps=0.0, prev_scs=0.0, prev_elapsed_s=clock.now(),
            decision="offload" if k % 2 == 0 else "full", scs=0.1 * k, motion_s=2.0, sensing_s=3.0,
            computation_s=0.0, transmission_s=0.0, ready_at_s=clock.now()))
        if k % 2 == 0:
            clock.send("rc", KEYS.offload(0), OffloadBatch(robot=0, timestep=k, frames=(frame,) * 33,
                                                           charged_bytes=WINDOW), charged_bytes=WINDOW)
    clock.sleep(1.0)
    log.append(["done", clock.now()])
    json.dump(log, open(out, "w"))
    udp.sendto(b"quit", ("127.0.0.1", udp_port))
    clock.close(), session.close()


def rc(port, udp_port, out, slow):
    session = open_client(port)
    clock = LockstepClock(session, KEYS, "rc")
    log = []
    clock.call_every(1.0, lambda: log.append(["tick", clock.now()]))
    for k in range(STEPS):
        clock.send("uav/0", KEYS.cmd(0), MotionCommand(robot=0, timestep=k, position_m=(10.0, 0.0, 0.0),
                                                       position_is_offset=True, yaw_deg=0.0, yaw_is_offset=True,
                                                       gimbal_tilt_deg=30.0, speed_factor=1.0 + k % 3,
                                                       issued_at_s=clock.now()))
        d = clock.wait_for(ReadinessReport, timeout_s=60.0)
        log.append(["report", d.msg.timestep, clock.now(), d.delivered_at_s])
        if k % 2 == 0:
            d = clock.wait_for(OffloadBatch, timeout_s=600.0)
            log.append(["window", d.msg.timestep, clock.now(), len(d.msg.frames)])
    json.dump(log, open(out, "w"))
    clock.close(), session.close()


if __name__ == "__main__":
    role, zport, uport, out, slow = sys.argv[1:6]
    {"master": master, "uav": uav, "rc": rc}[role](int(zport), int(uport), out, slow == "1")
