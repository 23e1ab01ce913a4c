"""Bad input never crashes, stalls or misleads the simulator: malformed frames, unknown messages,
wrong target ids, NaN/Inf/out-of-range setpoints, and a fuzz of random bytes and random well-formed
messages thrown at a flying vehicle, which must still fly where it was and still answer."""

from __future__ import annotations

import math
import random
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..conftest import FlatWorld
from ..harness import PX4_OFFBOARD, Client, running_sim, wait_until

PORT = 25940

# Messages that legitimately move or disarm a vehicle: the fuzz sends them to another system id so
# that what is checked is robustness, not obedience.
STEERING = {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
            "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
            "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "REQUEST_DATA_STREAM", "GIMBAL_MANAGER_SET_ATTITUDE",
            "GIMBAL_MANAGER_SET_PITCHYAW", "SET_ATTITUDE_TARGET", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE",
            "SET_HOME_POSITION", "SET_GPS_GLOBAL_ORIGIN", "PARAM_EXT_SET", "FILE_TRANSFER_PROTOCOL"}
ALL_COMMANDS = False   # the handler-exception sweep flips it
SAFE_COMMANDS = [mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE,
                 mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                 mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                 mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                 4242, 0, 65535,                      # no such commands
                 mavlink.MAV_CMD_WAYPOINT_USER_1]
FLOATS = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e38, -1e38, 1e-38, 123.456]


def _value(rng, t):
    if t == "float":
        return rng.choice(FLOATS) if rng.random() < 0.6 else rng.uniform(-1e6, 1e6)
    if t == "double":
        return rng.choice(FLOATS)
    if t == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 8)))
    bits = int("".join(ch for ch in t if ch.isdigit()) or 8)
    if t.startswith("u"):
        return rng.randrange(2 ** bits)
    return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


def random_message(rng, sysid):
    cls = rng.choice(list(mavlink.mavlink_map.values()))
    args = []
    for name, t, n in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths):
        if t == "char":
            args.append(bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, max(n, 1) + 1))))
        elif n:
            args.append([_value(rng, t) for _ in range(n)])
        elif name == "target_system":
            args.append(99 if cls.msgname in STEERING else rng.choice([0, sysid, 99]))
        elif name == "command" and cls.msgname in ("COMMAND_LONG", "COMMAND_INT"):
            args.append(rng.choice(SAFE_COMMANDS) if not ALL_COMMANDS else rng.randrange(0, 1100))
        else:
            args.append(_value(rng, t))
    return cls(*args)


def test_fuzz_flying_vehicle_still_flies_and_answers():
    rng = random.Random(20261214)
    with running_sim(FlatWorld(0.0), PORT, n=1, speed=3.0) as sim:
        c = Client(PORT)
        try:
            c.wait("HEARTBEAT", 5)
            v = sim.vehicles[0]
            wait_until(lambda: v.commander.gps_ok, 5, "gps")
            c.drain()
            c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 6.0, mavlink.MAV_PARAM_TYPE_REAL32)
            assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] > 5.0, 20, "takeoff")
            time.sleep(0.5)
            hold = v.position()
            sock, addr = c.m.port, ("127.0.0.1", PORT + 40)
            sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            sent = 0
            t_end = time.monotonic() + 4.0
            while time.monotonic() < t_end:
                kind = rng.random()
                if kind < 0.3:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                elif kind < 0.45:
                    # a valid-looking MAVLink 2 header with garbage after it
                    data = bytes([0xFD, rng.randrange(256), 0, 0, rng.randrange(256), 255, 190,
                                  *rng.randbytes(3)]) + rng.randbytes(rng.randrange(0, 260))
                else:
                    try:
                        data = random_message(rng, 1).pack(sender)
                    except Exception:
                        continue   # a field value pymavlink itself refuses to pack
                    if rng.random() < 0.1:   # flip a byte: bad CRC
                        b = bytearray(data)
                        b[rng.randrange(len(b))] ^= 0xFF
                        data = bytes(b)
                sock.sendto(data, addr)
                sent += 1
                if sent % 50 == 0:
                    time.sleep(0.005)
            assert sent > 500
            time.sleep(0.5)
            assert sim.t > 5.0 and not v.commander.crashed and v.commander.armed
            assert v.commander.mode == "HOLD"
            assert math.dist(v.position(), hold) < 1.0, (v.position(), hold)
            c.drain()
            ep = sim.endpoints[0]
            r0 = ep.rx_messages
            c.mav.ping_send(42, 9, 0, 0)
            try:
                assert c.wait("PING", 5, lambda m: m.seq == 9).time_usec == 42
            except AssertionError:
                raise AssertionError(f"rx {ep.rx_messages - r0} errors {ep.rx_errors} texts {v.statustexts[-5:]} "
                                     f"t {sim.t} links {[l.peers for l in ep.links]} {[l.errors for l in ep.links]}")
            c.drain()
            c.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            assert c.wait("PARAM_VALUE", 5, lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 6.0
            attitude = mavlink.MAVLINK_MSG_ID_ATTITUDE
            assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, attitude, 50000) == mavlink.MAV_RESULT_ACCEPTED
        finally:
            c.close()


def test_nan_inf_and_out_of_range_setpoints():
    with running_sim(FlatWorld(0.0), PORT + 100, n=1, speed=4.0) as sim:
        c = Client(PORT + 100)
        try:
            c.wait("HEARTBEAT", 5)
            v = sim.vehicles[0]
            wait_until(lambda: v.commander.gps_ok, 5, "gps")
            assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
            wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] > 2.0, 20, "takeoff")
            n0, e0, _ = v.world_to_local(*v.position())
            ned = mavlink.MAV_FRAME_LOCAL_NED
            c.mav.set_position_target_local_ned_send(0, 1, 1, ned, 2552, n0, e0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
            assert c.set_mode(PX4_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
            before = v.navigator.offboard.copy()
            for bad in ([math.inf, 0, -5], [math.nan, math.nan, math.nan], [0, -math.inf, -5]):
                c.mav.set_position_target_local_ned_send(0, 1, 1, ned, 2552, *bad, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.3)
            assert repr(v.navigator.offboard) == repr(before)          # ignored, not applied
            # far outside the world: clamped inside the fence
            c.mav.set_position_target_local_ned_send(0, 1, 1, ned, 2552, 1e9, -1e9, -1e9, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.3)
            sp = v.navigator.offboard
            assert 0 < sp.e < 530 and 0 < sp.n < 530 and -sp.d < 165
            # wrong target system: ignored
            arm_disarm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            c.mav.command_long_send(7, 1, arm_disarm, 0, 0, 21196, 0, 0, 0, 0, 0)   # a forced disarm (21196: force)
            time.sleep(0.3)
            assert v.commander.armed
            # NaN/Inf in commands
            denied = mavlink.MAV_RESULT_DENIED
            assert c.command(arm_disarm, math.nan) == denied
            assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, math.inf, 1000) == denied
            pitchyaw = mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
            assert c.command(pitchyaw, math.inf, 0, math.nan, math.nan, 0, 0, 1) == denied
            assert c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0,
                             91.0, 8.5, 500) == denied                       # latitude 91
            assert not v.commander.crashed and v.commander.armed
        finally:
            c.close()


def test_every_command_with_hostile_parameters_never_raises():
    """Each command the vehicle handles, thousands of times with NaN/Inf/huge/random parameters, in
    both flavours: no handler raises, and nothing it leaves behind makes a telemetry message unsendable."""
    from d3arc.config import Config
    from flight_sim.sim import Simulation

    values = [0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e38, -1e9, 21196.0, 4.0, 6.0, 90.0, 47.39, 8.54, 500.0]
    for flavour in ("px4", "ardupilot"):
        sim = Simulation(Config(), 1, flavour, world=FlatWorld(0.0), network=False)
        try:
            ep = sim.endpoints[0]
            sim.step_until(2.0)
            cmds = sorted(ep.commands.table)
            rng = random.Random(7)
            sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            parser = mavlink.MAVLink(None)
            for i in range(3000):
                cmd = rng.choice(cmds)
                p = [rng.choice(values) if rng.random() < 0.7 else rng.uniform(-1e3, 1e3) for _ in range(7)]
                m = parser.parse_buffer(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(sender))[0]
                ep.commands.table[cmd](m, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7],
                                       mavlink.MAV_FRAME_GLOBAL)
                if i % 50 == 0:
                    sim.step_until(sim.t + 0.1)
            sim.step_until(sim.t + 2.0)
            assert ep.tx_errors == 0
            assert all(map(math.isfinite, sim.vehicles[0].position()))
        finally:
            sim.close()
