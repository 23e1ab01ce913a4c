"""Failure injection (MAV_CMD_INJECT_FAILURE behind SYS_FAILURE_EN, as PX4 SITL's ``failure`` command)
and the clear "not here" answers: calibration commands UNSUPPORTED, the MAVLink shell told there is none."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..conftest import FlatWorld
from ..harness import connected_sim, wait_until

PORT = 26540
INJECT = mavlink.MAV_CMD_INJECT_FAILURE
OFF, OK = mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_OK


@pytest.fixture
def px4():
    with connected_sim(FlatWorld(0.0), PORT, n=1, speed=5.0) as sim_and_client:
        yield sim_and_client


def _set(c, name: bytes, value: float) -> None:
    c.drain()
    c.mav.param_set_send(1, 1, name, value, mavlink.MAV_PARAM_TYPE_INT32 if name == b"SYS_FAILURE_EN"
                         else mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait("PARAM_VALUE", 5, lambda m: m.param_id == name.decode())


def _airborne(sim, c, alt=6.0):
    v = sim.vehicles[0]
    wait_until(lambda: v.commander.gps_ok, 5, "gps")
    _set(c, b"MIS_TAKEOFF_ALT", alt)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.mode == "HOLD" and v.position()[2] - v.home[2] > alt - 0.7, 20, "takeoff")
    return v


def test_failure_injection_is_off_unless_enabled(px4):
    sim, c = px4
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, OFF, 1) == mavlink.MAV_RESULT_DENIED
    _set(c, b"SYS_FAILURE_EN", 1)
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SENSOR_AIRSPEED, OFF, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_SLOW, 1) == \
        mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, OFF, 7) == mavlink.MAV_RESULT_DENIED  # no rotor 7


def test_motor_off_in_the_air_brings_it_down(px4):
    sim, c = px4
    _set(c, b"SYS_FAILURE_EN", 1)
    v = _airborne(sim, c)
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, OFF, 1) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.crashed, 30, "the fall")
    assert v.body.motors.thrust[0] == 0.0


def test_gps_off_lands_and_ok_gives_the_fix_back(px4):
    sim, c = px4
    _set(c, b"SYS_FAILURE_EN", 1)
    v = _airborne(sim, c)
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SENSOR_GPS, OFF, 0) == mavlink.MAV_RESULT_ACCEPTED
    assert v.commander.mode == "LAND"
    gps = c.wait("GPS_RAW_INT", 5, fresh=True)
    assert gps.fix_type == mavlink.GPS_FIX_TYPE_NO_GPS
    wait_until(lambda: v.commander.landed, 40, "landed")
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SENSOR_GPS, OK, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.wait("GPS_RAW_INT", 5, lambda m: m.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX, fresh=True)


def test_battery_off_lands(px4):
    sim, c = px4
    _set(c, b"SYS_FAILURE_EN", 1)
    v = _airborne(sim, c)
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_BATTERY, OFF, 0) == mavlink.MAV_RESULT_ACCEPTED
    wait_until(lambda: v.commander.mode == "LAND", 5, "emergency battery landing")
    assert c.wait("BATTERY_STATUS", 5, fresh=True).battery_remaining == 0


def test_rc_and_mavlink_signal_loss(px4):
    sim, c = px4
    v = sim.vehicles[0]
    _set(c, b"SYS_FAILURE_EN", 1)
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL, OFF, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.mav.manual_control_send(1, 500, 0, 500, 0, 0)
    time.sleep(0.5)
    assert v.sticks is None          # the sticks never arrived
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_RC_SIGNAL, OK, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.mav.manual_control_send(1, 500, 0, 500, 0, 0)
    wait_until(lambda: v.sticks is not None, 3, "sticks")
    # MAVLink signal: acknowledged, then silent on the link, and back with FAILURE_TYPE_OK
    assert c.command(INJECT, mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, OFF, 0) == mavlink.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    c.drain()
    assert c.m.recv_match(blocking=True, timeout=1.5) is None
    c.mav.command_long_send(1, 1, INJECT, 0, mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, OK, 0, 0, 0, 0, 0)
    c.wait("HEARTBEAT", 5)


def test_calibration_and_shell_answer_at_once(px4):
    sim, c = px4
    assert c.command(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 1, 0, 0, 0, 0, 0, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(mavlink.MAV_CMD_DO_START_MAG_CAL, 0, 0, 1, 0, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    c.drain()
    data = list(b"ls\n".ljust(70, b"\0"))
    c.mav.serial_control_send(mavlink.SERIAL_CONTROL_DEV_SHELL,
                              mavlink.SERIAL_CONTROL_FLAG_RESPOND | mavlink.SERIAL_CONTROL_FLAG_EXCLUSIVE, 0, 0, 3,
                              data)
    reply = c.wait("SERIAL_CONTROL", 3)
    assert reply.flags & mavlink.SERIAL_CONTROL_FLAG_REPLY
    assert b"no shell" in bytes(reply.data[:reply.count])
