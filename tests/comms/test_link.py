"""The shaped link on the simulation clock: offload timing at 100 m, one radio per robot, CFA radius,
link outage, direct mode. Real Zenoh on loopback; the participants are threads here (the process test
is test_lockstep.py)."""

import dataclasses
import math
import threading
import time

import pytest

from d3arc.channel import ChannelModel
from comms.clock import LockstepClock, WallClock
from comms.keys import Keys, uav_node
from comms.link import BROADCAST, LinkShaper, fixed_positions
from comms.messages import Cfa, Frame, LinkNotice, MissionControl, MotionCommand, OffloadBatch
from comms.time_master import TimeMaster
from d3arc.config import Config
from .conftest import wait_matching

C = 299_792_458.0
B = 20e6
WINDOW = 33 * 519_000


def fixed_channel() -> ChannelModel:
    cfg = Config()
    net = dataclasses.replace(cfg.network, bandwidth_fixed_hz=B, shadow_fading_db=0.0)
    return ChannelModel(net, cfg.sensing, seed=1)


def hand_rate(d, b=B):
    l0 = 20 * math.log10(2.4e9) + 20 * math.log10(4 * math.pi / C)
    pl = l0 + 38 * math.log10(d)
    p = min(max(-80 + pl, 14), 33)
    snr = p - pl + 158 - 10 * math.log10(b)
    return b * min(max(math.log2(1 + 10 ** (snr / 10)), 0.12), 4)


class Mission:
    """A router hosting the master and shaper, and one lockstep clock per node on its own client."""

    def __init__(self, zenoh_net, positions, model=None, name="linktest"):
        self.router, client = zenoh_net
        self.keys = Keys(name)
        self.shaper = LinkShaper(self.router, self.keys, model or fixed_channel(), fixed_positions(positions))
        self.master = TimeMaster(self.router, self.keys, positions, shaper=self.shaper)
        self.clocks = {n: LockstepClock(client(), self.keys, n) for n in positions}
        self.errors = []

    def run(self, **bodies):
        def wrap(node, fn):
            try:
                fn(self.clocks[node])
            except Exception as e:  # reported by the test, not lost in a thread
                self.errors.append((node, e))
            finally:
                self.clocks[node].close()

        self.master.start()
        threads = [threading.Thread(target=wrap, args=(n.replace("_", "/"), f)) for n, f in bodies.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        self.master.close()
        self.shaper.close()
        assert not self.errors, self.errors
        assert not any(t.is_alive() for t in threads)


def broadcaster(topic, msg, at, until):
    def body(clock):
        clock.sleep_until(at)
        clock.send(BROADCAST, topic, msg)
        clock.sleep_until(until)
    return body


def listener(heard, node, kind, timeout):
    def body(clock):
        d = clock.wait_for(kind, timeout_s=timeout)
        heard[node] = None if d is None else (d.msg, clock.now())
    return body


def window_batch(robot, t):
    frame = Frame(jpeg=b"\xff\xd8" + bytes(1000) + b"\xff\xd9", sim_time_s=t, position_m=(100.0, 0.0, 20.0),
                  attitude_deg=(0.0, 0.0, 90.0), gimbal_deg=(45.0, 0.0))
    return OffloadBatch(robot=robot, timestep=0, frames=(frame,) * 33, charged_bytes=WINDOW, sent_at_s=t)


def test_33_frame_offload_at_100m_arrives_at_the_modelled_time(zenoh_net):
    mission = Mission(zenoh_net, {"rc": (0.0, 0.0, 0.0), "uav/0": (100.0, 0.0, 0.0)})
    t_send = 2.0
    modelled = WINDOW * 8 / hand_rate(100.0)       # 137.0 Mbit at ~17.1 Mbit/s
    seen = {}

    def uav(clock):
        clock.sleep_until(t_send)
        clock.send("rc", mission.keys.offload(0), window_batch(0, t_send), charged_bytes=WINDOW)
        clock.sleep_until(60.0)

    def rc(clock):
        # Looking at the inbox just before the modelled arrival must find nothing.
        assert clock.wait_for(OffloadBatch, timeout_s=t_send + modelled - 1e-6) is None
        seen["before"] = clock.now()
        d = clock.wait_for(OffloadBatch, timeout_s=10.0)
        seen["at"], seen["delivery"] = clock.now(), d

    mission.run(uav_0=uav, rc=rc)
    assert seen["before"] == pytest.approx(t_send + modelled - 1e-6)
    assert seen["at"] == pytest.approx(t_send + modelled, abs=1e-9)
    assert seen["delivery"].delivered_at_s >= t_send + modelled - 1e-9
    assert len(seen["delivery"].msg.frames) == 33
    rec = [r for r in mission.shaper.records if r.src == "uav/0"][0]
    assert (rec.charged_bytes, rec.distance_m) == (WINDOW, 100.0)
    assert rec.rate_bps == pytest.approx(hand_rate(100.0)) and rec.end_s - rec.start_s == pytest.approx(modelled)


def test_one_transmission_at_a_time_in_order(zenoh_net):
    mission = Mission(zenoh_net, {"rc": (0.0, 0.0, 0.0), "uav/0": (100.0, 0.0, 0.0)})
    small = MotionCommand(0, 0, (0.0, 0.0, 0.0), True, 0.0, True, 0.0)  # any small message
    got = []
    one = WINDOW * 8 / hand_rate(100.0)

    def uav(clock):
        clock.sleep_until(1.0)
        clock.send("rc", "w1", window_batch(0, 1.0), charged_bytes=WINDOW)
        clock.send("rc", "w2", window_batch(0, 1.0), charged_bytes=WINDOW)
        clock.send("rc", "s", small)
        clock.sleep_until(60.0)

    def rc(clock):
        for _ in range(3):
            d = clock.wait_for(None, timeout_s=60.0)
            got.append((d.topic, clock.now()))

    mission.run(uav_0=uav, rc=rc)
    assert [g[0] for g in got] == ["w1", "w2", "s"]
    assert got[0][1] == pytest.approx(1.0 + one) and got[1][1] == pytest.approx(1.0 + 2 * one)
    assert got[2][1] > got[1][1]


def test_cfa_reaches_robots_within_radius_and_always_the_rc(zenoh_net):
    positions = {"rc": (400.0, 400.0, 0.0), "uav/0": (0.0, 0.0, 20.0), "uav/1": (60.0, 0.0, 20.0),
                 "uav/2": (0.0, 99.0, 20.0), "uav/3": (101.0, 0.0, 20.0)}
    mission = Mission(zenoh_net, positions)
    cfa = Cfa(sender=0, timestep=2, position_m=(0.0, 0.0, 20.0), yaw_deg=45.0, confidence=0.6, sent_at_s=1.0)
    heard = {}

    listeners = {n.replace("/", "_"): listener(heard, n, Cfa, 5.0) for n in positions if n != "uav/0"}
    mission.run(uav_0=broadcaster(mission.keys.cfa(), cfa, 1.0, 5.0), **listeners)
    assert heard["uav/1"][0] == cfa and heard["uav/2"][0] == cfa and heard["rc"][0] == cfa
    assert heard["uav/3"] is None
    # One transmission, charged at the rate to the farthest receiver (the RC at 563 m: se floor).
    assert heard["uav/1"][1] == heard["uav/2"][1] == heard["rc"][1] > 1.0
    rec = [r for r in mission.shaper.records if r.src == "uav/0"][0]
    assert rec.dest == "rc,uav/1,uav/2" and rec.rate_bps == pytest.approx(0.12 * B)


def test_outage_tells_the_sender(zenoh_net):
    mission = Mission(zenoh_net, {"rc": (0.0, 0.0, 0.0), "uav/0": (50.0, 0.0, 0.0)})
    mission.shaper.set_outage("uav/0")
    out = {}

    def uav(clock):
        clock.sleep_until(1.0)
        seq = clock.send("rc", mission.keys.offload(0), window_batch(0, 1.0), charged_bytes=WINDOW)
        d = clock.wait_for(LinkNotice, timeout_s=5.0)
        out["notice"], out["seq"], out["t"] = d.msg, seq, clock.now()

    def rc(clock):
        out["rc"] = clock.wait_for(OffloadBatch, timeout_s=10.0)

    mission.run(uav_0=uav, rc=rc)
    assert out["notice"].seq == out["seq"] and out["notice"].reason.startswith("no-path")
    assert out["t"] == 1.0 and out["rc"] is None
    assert [r.delivered for r in mission.shaper.records] == [False]


def test_direct_mode_for_real_hardware(zenoh_net):
    _, client = zenoh_net
    keys = Keys("directtest")
    sa = client()
    a, b = WallClock(sa, keys, uav_node(0)), WallClock(client(), keys, "rc")
    wait_matching(sa, keys.radio_rx("rc"))
    wait_matching(sa, keys.radio_rx("all"))
    cfa = Cfa(sender=0, timestep=0, position_m=(1.0, 2.0, 3.0), yaw_deg=0.0, confidence=0.55)
    a.send(BROADCAST, keys.cfa(), cfa)
    a.send("rc", keys.offload(0), window_batch(0, 0.0))
    assert b.wait_for(Cfa, timeout_s=5.0).msg == cfa
    assert len(b.wait_for(OffloadBatch, timeout_s=5.0).msg.frames) == 33
    assert a.wait_for(Cfa, timeout_s=0.2) is None  # a broadcast is not heard by its sender
    a.close(), b.close()


def test_a_vanished_participant_does_not_freeze_the_clock(zenoh_net):
    router, client = zenoh_net
    keys = Keys("losttest")
    lost = []
    master = TimeMaster(router, keys, ["rc", "uav/0"], on_lost=lost.append)
    rc, doomed_session = LockstepClock(client(), keys, "rc"), client()
    doomed = LockstepClock(doomed_session, keys, "uav/0")
    master.start()
    done = []

    def rc_body():
        rc.sleep_until(5.0)
        done.append(rc.now())

    t = threading.Thread(target=rc_body)
    t.start()
    doomed.sleep_until(1.0)
    doomed_session.close()  # as if the process died: no leave request, its token goes
    t.join(20)
    assert done == [5.0] and lost == ["uav/0"]
    rc.close()
    master.close()


def test_the_grace_for_a_lost_token_does_not_keep_an_ending_process_alive(zenoh_net):
    # The tokens of a mission's last participants go as it ends: a grace timer that Python's exit joins
    # held flight-sim for PRESENCE_GRACE_S after every mission.
    router, _ = zenoh_net
    keys = Keys("gracetest")
    master = TimeMaster(router, keys, ["rc", "uav/0"])
    before = set(threading.enumerate())
    master._on_presence(keys.presence("uav/0"), True)
    master._on_presence(keys.presence("uav/0"), False)
    graces = [t for t in threading.enumerate() if t not in before and isinstance(t, threading.Timer)]
    assert graces and all(t.daemon for t in graces)
    master.close()


def test_rc_broadcast_reaches_every_robot_and_the_simulator_at_once(zenoh_net):
    positions = {"rc": (0.0, 0.0, 0.0), "uav/0": (10.0, 0.0, 20.0), "uav/1": (500.0, 0.0, 20.0)}
    mission = Mission(zenoh_net, positions)
    at_sim, heard = [], {}
    mission.shaper.attach_local("sim", lambda d: at_sim.append((d.msg, mission.master.t)), MissionControl)
    stop = MissionControl(command="terminate", mission="linktest", reason="eta_min reached", at_s=3.0,
                          success=True)

    mission.run(rc=broadcaster(mission.keys.control(), stop, 3.0, 4.0),
                uav_0=listener(heard, "uav/0", MissionControl, 10.0),
                uav_1=listener(heard, "uav/1", MissionControl, 10.0))
    assert heard == {"uav/0": (stop, 3.0), "uav/1": (stop, 3.0)}
    assert at_sim == [(stop, 3.0)]


def test_handlers_run_at_the_delivery_time(zenoh_net):
    mission = Mission(zenoh_net, {"rc": (0.0, 0.0, 0.0), "uav/0": (100.0, 0.0, 0.0)})
    seen = []
    mission.clocks["rc"].on(OffloadBatch, lambda d: seen.append((mission.clocks["rc"].now(), d.delivered_at_s)))

    def uav(clock):
        clock.sleep_until(1.0)
        clock.send("rc", "w", window_batch(0, 1.0))  # charged as the batch's own charged_bytes says
        clock.sleep_until(30.0)

    def rc(clock):
        clock.sleep_until(20.0)
        assert clock.wait_for(OffloadBatch, timeout_s=0) is None  # a handled delivery is not queued

    mission.run(uav_0=uav, rc=rc)
    assert len(seen) == 1 and seen[0][0] == seen[0][1] == pytest.approx(1.0 + WINDOW * 8 / hand_rate(100.0))


def test_early_release_grants_a_part_while_the_rest_steps_and_shapes_its_messages_after(zenoh_net):
    """advance_releasing (comms/clock.py, early release): uav/0's grant goes out while the world still
    steps; what it sends meanwhile is shaped once the step is over, with the positions the end of the
    step gives, and reaches the RC at the time a grant at the end would have given it."""
    router, client = zenoh_net
    keys = Keys("early")
    world = {"t": 0.0, "stepping": False}
    released_while_stepping, shaped_while_stepping = [], []
    sent_during_step = threading.Event()

    def positions(_t):
        shaped_while_stepping.append(world["stepping"])
        return {"rc": (0.0, 0.0, 0.0), "uav/0": (100.0 + world["t"], 0.0, 0.0)}

    def advance(t_from, t_to, woken, release):
        world["stepping"] = True
        if "uav/0" in woken:
            release("uav/0")
            # The released participant runs on and sends while the rest of the world steps; its
            # envelope reaches the shaper before the step ends.
            released_while_stepping.append(sent_during_step.wait(10.0) and shaper.has_received("uav/0", 1, 10.0))
        world["t"], world["stepping"] = t_to, False

    shaper = LinkShaper(router, keys, fixed_channel(), positions)
    master = TimeMaster(router, keys, ["rc", "uav/0"], shaper=shaper, advance_releasing=advance, max_step_s=0.5)
    uav, rc = LockstepClock(client(), keys, "uav/0"), LockstepClock(client(), keys, "rc")
    got = []

    def uav_body():
        uav.sleep_until(1.0)
        uav.send("rc", "w", window_batch(0, 1.0), charged_bytes=WINDOW)
        sent_during_step.set()
        uav.sleep_until(3.0)
        uav.close()

    def rc_body():
        d = rc.wait_for(None, timeout_s=20.0)
        got.append((d.topic, rc.now(), d.sent_at_s))
        rc.close()

    master.start()
    threads = [threading.Thread(target=b) for b in (uav_body, rc_body)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    master.close()
    shaper.close()
    assert not any(t.is_alive() for t in threads)
    assert released_while_stepping and released_while_stepping[0]    # the grant came before the step ended
    assert shaped_while_stepping == [False]                            # one message, shaped after its step
    # Sent at 1.0 s from 101 m (where the step that ended at 1.0 s put uav/0).
    assert got == [("w", pytest.approx(1.0 + WINDOW * 8 / hand_rate(101.0)), 1.0)]


def test_forged_envelopes_are_refused_before_they_are_counted(zenoh_net):
    """An envelope on another sender's tx key, from a robot the mission does not have, or on a node's rx
    key but not addressed to it, is dropped (counted by kind) and never counted: a counted one would make
    the master, or the node's clock, wait for (or skip) a delivery that never was."""
    from comms import messages as m
    from comms.link import Inbox
    from comms.messages import RadioEnvelope

    router, client = zenoh_net
    keys = Keys("forged")
    shaper = LinkShaper(router, keys, fixed_channel(), fixed_positions({"rc": (0, 0, 0), "uav/0": (10, 0, 20)}),
                        nodes=["rc", "uav/0"])
    inbox = Inbox(client(), keys, "rc")
    hostile = client()
    m.DROPS.clear()

    def env(src, dest, seq=1):
        payload = MissionControl(command="stop", mission="forged").encode()
        return RadioEnvelope(src=src, dest=dest, seq=seq, topic="control", payload=payload, sent_at_s=0.0).encode()

    try:
        wait_matching(hostile, keys.radio_tx("uav/0"))
        hostile.put(keys.radio_tx("uav/0"), env("uav/3", "rc"))      # another robot's envelope on uav/0's key
        hostile.put(keys.radio_tx("uav/7"), env("uav/7", "rc"))      # no robot of this mission
        hostile.put(keys.radio_tx("uav/0"), env("uav/0", "rc"))      # uav/0's own: counted
        assert shaper.has_received("uav/0", 1, 10.0)
        assert dict(shaper.received_from) == {"uav/0": 1}
        wait_matching(hostile, keys.radio_rx("rc"))
        hostile.put(keys.radio_rx("rc"), env("uav/0", "uav/5"))      # on rc's key, for someone else
        hostile.put(keys.radio_rx("rc"), env("uav/0", "rc"))         # as the shaper delivers: counted
        deadline = time.monotonic() + 10
        while inbox.received < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert inbox.received == 1
        assert m.DROPS.snapshot() == {f"{keys.radio_tx_all()}: wrong-sender": 1,
                                      f"{keys.radio_tx_all()}: unknown-robot": 1,
                                      f"{keys.radio_rx('rc')}: wrong-address": 1}
    finally:
        inbox.close()
        shaper.close()
        m.DROPS.clear()
