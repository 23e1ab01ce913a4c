"""MAVLink 2 signing between the agent's link and flight-sim (issue 22, "who may speak").

Without the network: the key file's checks, and the transport's signatures as pymavlink (the vehicle's
parser) checks them. With flight-sim (signing on from the scenario's key file): a stranger's unsigned
commands and setpoints get nothing, a replayed signed command is refused, and the agent's signed link
connects, arms and takes off. Ports 35540+/35580+ keep it away from test_link.py's.
"""

from __future__ import annotations

import asyncio
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config import ConfigError, load
from d3arc.config.keys import read_keys, signing_keys
from flight_sim.autopilot.signing import sign_and_check
from uav_agent.autopilot import AutopilotError, open_link
from uav_agent.autopilot.transport import Signer

from ..agent_simproc import flight_sim

KEY = bytes(range(1, 33))
OTHER = bytes(range(101, 133))


def _key_file(tmp_path, text: str):
    path = tmp_path / "keys.txt"
    path.write_text(text)
    return path


# ---------------------------------------------------------------- the key file
def test_a_single_key_serves_every_vehicle(tmp_path):
    keys = read_keys(_key_file(tmp_path, f"# the fleet's key\n{KEY.hex()}\n"))
    assert keys.for_sysid(1) == keys.for_sysid(7) == KEY
    assert KEY.hex() not in repr(keys)


def test_a_key_per_vehicle(tmp_path):
    keys = read_keys(_key_file(tmp_path, f"1 {KEY.hex()}\n2 {OTHER.hex()}  # second\n"))
    assert (keys.for_sysid(1), keys.for_sysid(2)) == (KEY, OTHER)
    with pytest.raises(ConfigError, match="no signing key for vehicle system id 3"):
        keys.for_sysid(3)


@pytest.mark.parametrize("text, says", [
    ("", "holds no key"),
    ("abcd\n", "64 hex digits"),
    ("zz" * 32 + "\n", "64 hex digits"),
    ("00" * 32 + "\n", "all-zero"),
    (f"1 {KEY.hex()}\n1 {OTHER.hex()}\n", "has a key already"),
    (f"0 {KEY.hex()}\n", "1..255"),
    (f"{KEY.hex()}\n2 {OTHER.hex()}\n", "expected one key alone"),
])
def test_a_bad_key_file_says_where_without_the_key(tmp_path, text, says):
    with pytest.raises(ConfigError, match=says) as err:
        read_keys(_key_file(tmp_path, text))
    assert "security.mavlink_key_file" in str(err.value) and KEY.hex() not in str(err.value)


def test_signing_is_off_by_default_and_the_scenario_names_the_file(tmp_path):
    assert signing_keys(load()) is None
    path = _key_file(tmp_path, KEY.hex())
    assert signing_keys(load(None, [f"security.mavlink_key_file={path}"])).for_sysid(1) == KEY
    with pytest.raises(ConfigError, match="cannot read"):
        signing_keys(load(None, [f"security.mavlink_key_file={tmp_path / 'absent'}"]))


def test_signing_needs_the_links_own_transport():
    with pytest.raises(AutopilotError, match="udpin"):
        open_link("px4", "udpout://127.0.0.1:35580", system_id=1, signing_key=KEY)


# ---------------------------------------------------------------- the transport's signatures
def _vehicle_parser(key: bytes):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    sign_and_check(p, key, sign_outgoing=False)
    return p


def _heartbeat(seq: int = 0) -> bytearray:
    m = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    packer = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    packer.seq = seq
    return bytearray(m.pack(packer))


def _accepted(parser, data: bytes) -> list[str]:
    return [m.get_type() for m in parser.parse_buffer(data) or ()]


def test_the_transport_signs_as_pymavlink_checks_and_a_replay_is_refused():
    signer = Signer(KEY)
    frame = _heartbeat()
    signed = signer.sign(frame, 10 + frame[1], mavlink.MAVLink_heartbeat_message.crc_extra)
    parser = _vehicle_parser(KEY)
    assert _accepted(parser, signed) == ["HEARTBEAT"]
    assert _accepted(parser, signed) == ["BAD_DATA"]            # the same timestamp again: a replay
    later = _heartbeat(1)
    assert _accepted(parser, signer.sign(later, 10 + later[1], mavlink.MAVLink_heartbeat_message.crc_extra)) == \
        ["HEARTBEAT"]
    wrong = _heartbeat(2)
    assert _accepted(_vehicle_parser(OTHER), Signer(KEY).sign(wrong, 10 + wrong[1], 50)) == ["BAD_DATA"]
    assert _accepted(_vehicle_parser(KEY), bytes(_heartbeat(3))) == ["BAD_DATA"]   # unsigned
    radio = mavlink.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7).pack(mavlink.MAVLink(None, 51, 68))
    assert _accepted(_vehicle_parser(KEY), radio) == ["RADIO_STATUS"]   # the one taken unsigned


# ---------------------------------------------------------------- against flight-sim
BASE, LISTEN = 35540, 35580


def _stranger(signing_key: bytes | None = None):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{LISTEN}", source_system=250, source_component=190,
                                      dialect="ardupilotmega")
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True, link_id=7)
    # Heard from until the vehicle answers (UDP: it sends to whoever spoke, once its port is open).
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is not None:
            return conn      # the vehicle's, signed: readable without the key
    raise AssertionError("no HEARTBEAT from flight-sim")


def _acks(conn, command: int, wait_s: float) -> int:
    n, end = 0, time.monotonic() + wait_s
    while time.monotonic() < end:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if m is not None and m.command == command:
            n += 1
    return n


def _request_version(conn) -> None:
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                               mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)


async def _agent_flies(conn):
    link = open_link("px4", f"udpin://127.0.0.1:{BASE}", system_id=1, signing_key=KEY)
    await link.connect()
    try:
        await link.wait_healthy(30)
        await link.arm()
        reached = await link.takeoff(5.0, timeout_s=60)
        assert reached.altitude_m >= 4.5 and reached.armed
        # A stranger's setpoint 30 m away, unsigned, while the vehicle is in OFFBOARD: no effect.
        here = await link.telemetry()
        for _ in range(20):
            conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                        here.north_m + 30.0, here.east_m, -5.0,
                                                        0, 0, 0, 0, 0, 0, 0, 0)
            await asyncio.sleep(0.05)
        after = await link.telemetry(after_ms=here.time_boot_ms + 2000)
        assert after.distance_to(*here.position) < 1.5
        await link.land(timeout_s=90)
    finally:
        await link.close()


@pytest.mark.e2e
@pytest.mark.timeout(150)
def test_only_signed_traffic_commands_the_vehicle(tmp_path):
    path = _key_file(tmp_path, f"1 {KEY.hex()}\n")
    with flight_sim(tmp_path, "--vehicles", "1", "--set", f"security.mavlink_key_file={path}",
                    base_port=BASE, listen_port=LISTEN, speed=4.0):
        stranger = _stranger()
        _request_version(stranger)
        stranger.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        assert _acks(stranger, mavlink.MAV_CMD_REQUEST_MESSAGE, 1.5) == 0
        assert _acks(stranger, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5) == 0

        # One who has the key is answered; the same signed bytes again (captured, re-sent) are not.
        keyed = _stranger(KEY)
        captured = keyed.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        signed = bytes(captured.pack(keyed.mav))
        assert signed[2] & 0x01
        keyed.write(signed)
        assert _acks(keyed, mavlink.MAV_CMD_REQUEST_MESSAGE, 1.5) == 1
        for _ in range(3):
            keyed.write(signed)
        assert _acks(keyed, mavlink.MAV_CMD_REQUEST_MESSAGE, 1.5) == 0

        asyncio.run(_agent_flies(stranger))
        stranger.close()
        keyed.close()


def test_the_agent_refuses_a_bad_key_file_before_it_starts(tmp_path, capsys):
    from uav_agent import exits
    from uav_agent.cli import main

    bad = _key_file(tmp_path, f"2 {KEY.hex()}\n")     # no key for robot 0 (sysid 1)
    assert main(["--id", "0", "--set", f"security.mavlink_key_file={bad}"]) == exits.CONFIG_ERROR
    err = capsys.readouterr().err
    assert "no signing key for vehicle system id 1" in err and KEY.hex() not in err
