"""The pieces that make an agent's view of its vehicle independent of this machine's speed in lockstep:
the common tick grid, the transport's input accounting, and stamp-ordered waits on telemetry."""

import asyncio
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

# HEARTBEAT fields (type, autopilot, base_mode, custom_mode, system_status): a PX4 quadrotor's, MAVSDK's own.
VEHICLE_HEARTBEAT = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_ACTIVE)
MAVSDK_HEARTBEAT = (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
HEARTBEAT, LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def test_every_agent_ticks_on_one_grid():
    from uav_agent.motion import next_grid_time

    # Two agents at different phases ask for the same next instant, as the same float.
    assert next_grid_time(17.23, 0.1) == next_grid_time(17.2999, 0.1) == 17.3
    # Strictly after now, also when now is itself a grid instant (float noise included).
    assert next_grid_time(0.30000000000000004, 0.1) == 0.4
    assert next_grid_time(0.0, 0.4) == 0.4
    assert next_grid_time(15.2, 0.4) == 15.6


class RecordingMavsdk:
    """Stands in for MAVSDK's raw connection: records what the transport hands over."""

    def __init__(self):
        self.passed: list[bytes] = []

    def subscribe_raw_bytes_to_be_sent(self, _callback):
        return object()

    def unsubscribe_raw_bytes_to_be_sent(self, _handle):
        pass

    def pass_received_raw_bytes(self, data: bytes) -> None:
        time.sleep(0.01)   # as if MAVSDK took a while: input_pending must cover it
        self.passed.append(data)


def test_transport_counts_what_it_hands_to_mavsdk_and_says_when_the_socket_is_empty():
    from uav_agent.autopilot.transport import UdpRawTransport

    sink = RecordingMavsdk()
    port = _free_udp_port()
    transport = UdpRawTransport(sink, "127.0.0.1", port)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        step = b"".join(mav.local_position_ned_encode(100 * k, 0, 0, 0, 0, 0, 0).pack(mav) for k in range(3))
        for _ in range(4):
            vehicle.sendto(step + mav.heartbeat_encode(*VEHICLE_HEARTBEAT).pack(mav), ("127.0.0.1", port))
        # Loopback delivers within sendto: the datagrams are waiting, or being handed over, now.
        assert transport.input_pending()
        deadline = time.monotonic() + 5.0
        while transport.input_pending() and time.monotonic() < deadline:
            time.sleep(0.001)
        assert not transport.input_pending()
        assert len(sink.passed) == 4
        assert transport.received[(1, LOCAL_POSITION_NED)] == 12 and transport.received[(1, HEARTBEAT)] == 4
    finally:
        vehicle.close()
        transport.close()


def test_transport_numbers_the_links_packets_and_mavsdks_in_one_sequence():
    """The link packs its own messages (setpoints, commands) and MAVSDK sends its own (heartbeats),
    both as system 245 / component 190: the vehicle, and the lockstep gate, unwrap one sequence per
    source, so the transport gives every packet the next number (and its checksum again)."""
    from uav_agent.autopilot.transport import UdpRawTransport

    port = _free_udp_port()
    transport = UdpRawTransport(RecordingMavsdk(), "127.0.0.1", port)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)   # 260 datagrams in one burst
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    try:
        mav = mavlink.MAVLink(None, 1, 1)
        vehicle.sendto(mav.heartbeat_encode(*VEHICLE_HEARTBEAT).pack(mav),
                       ("127.0.0.1", port))       # the vehicle speaks first: now the transport knows its peer
        deadline = time.monotonic() + 5.0
        while transport.peer is None and time.monotonic() < deadline:
            time.sleep(0.001)
        link_side = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        mavsdk_side = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        for _ in range(130):
            mavsdk_side.seq = 77            # MAVSDK's own counter, unrelated to the link's
            transport._outgoing(mavsdk_side.heartbeat_encode(*MAVSDK_HEARTBEAT).pack(mavsdk_side))
            transport.send_packed(link_side.set_position_target_local_ned_encode(
                0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 2552, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0.5, 0).pack(link_side))
        parser = mavlink.MAVLink(None)
        got = []
        while len(got) < 260:
            got += [m for m in parser.parse_buffer(vehicle.recv(65535)) or []]
        assert [m.get_type() for m in got] == ["HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED"] * 130
        assert [m.get_seq() for m in got] == [k % 256 for k in range(260)]   # one sequence, every checksum good
        assert transport.packets_sent == 260
        assert got[1].x == 1.0 and got[1].z == -3.0 and got[1].yaw == 0.5
        # A message of another dialect (ArduPilot's AHRS): its CRC_EXTRA is found from its own checksum.
        from pymavlink.dialects.v20 import ardupilotmega
        other = ardupilotmega.MAVLink(None, srcSystem=245, srcComponent=190)
        other.seq = 9
        transport._outgoing(other.ahrs_encode(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7).pack(other))
        transport._outgoing(other.ahrs_encode(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7).pack(other))
        parser = ardupilotmega.MAVLink(None)
        more = [m for _ in range(2) for m in parser.parse_buffer(vehicle.recv(65535)) or []]
        assert [(m.get_type(), m.get_seq()) for m in more] == [("AHRS", 260 % 256), ("AHRS", 261 % 256)]
    finally:
        vehicle.close()
        transport.close()


def _free_udp_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    return port


def test_transport_decodes_what_the_link_listens_to_and_drops_a_corrupt_frame_with_a_warning(caplog):
    from uav_agent.autopilot.transport import UdpRawTransport

    sink = RecordingMavsdk()
    port = _free_udp_port()
    transport = UdpRawTransport(sink, "127.0.0.1", port)
    got: list = []
    transport.listen({LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE}, got.extend)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        position = mav.local_position_ned_encode(1200, 1.5, -2.25, -40.0, 0.1, 0.0, -0.5).pack(mav)
        obstacles = mav.obstacle_distance_encode(1200, mavlink.MAV_DISTANCE_SENSOR_LASER, [150] * 72, 0, 20, 3000, 5.0,
                                                 0.0, mavlink.MAV_FRAME_BODY_FRD).pack(mav)
        attitude = mav.attitude_encode(1200, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0).pack(mav)
        corrupt = bytearray(mav.local_position_ned_encode(1300, 9.0, 9.0, 9.0, 0, 0, 0).pack(mav))
        corrupt[-1] ^= 0xFF                                  # a checksum byte: the frame fails its CRC
        vehicle.sendto(position + attitude + obstacles, ("127.0.0.1", port))
        vehicle.sendto(bytes(corrupt), ("127.0.0.1", port))
        assert transport.wait_input(lambda: len(sink.passed) == 2 and not transport.input_pending(), 5.0)
        # Only the ids listened to, in order, with pymavlink's field names and values.
        assert [(name, sysid, compid, msgid) for name, sysid, compid, msgid, _ in got] == [
            ("LOCAL_POSITION_NED", 3, 1, LOCAL_POSITION_NED),
            ("OBSTACLE_DISTANCE", 3, 1, mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE), (None, 3, 0, LOCAL_POSITION_NED)]
        fields = got[0][4]
        assert (fields["time_boot_ms"], fields["x"], fields["y"], fields["z"]) == (1200, 1.5, -2.25, -40.0)
        assert got[1][4]["distances"] == [150] * 72 and got[1][4]["frame"] == mavlink.MAV_FRAME_BODY_FRD
        assert got[2][4] is None
        assert any("dropped" in r.getMessage() and f"message {LOCAL_POSITION_NED}" in r.getMessage()
                   for r in caplog.records)
        # MAVSDK still got every datagram, whole.
        assert sink.passed == [position + attitude + obstacles, bytes(corrupt)]
    finally:
        vehicle.close()
        transport.close()


def test_transport_withholds_from_mavsdk_the_telemetry_only_the_link_reads():
    from uav_agent.autopilot.transport import UdpRawTransport

    sink = RecordingMavsdk()
    port = _free_udp_port()
    transport = UdpRawTransport(sink, "127.0.0.1", port)
    got: list = []
    transport.listen({HEARTBEAT, LOCAL_POSITION_NED}, got.extend, withhold_ids={LOCAL_POSITION_NED})
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        position = mav.local_position_ned_encode(100, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav)
        heartbeat = mav.heartbeat_encode(*VEHICLE_HEARTBEAT).pack(mav)
        vehicle.sendto(position + heartbeat, ("127.0.0.1", port))
        vehicle.sendto(position, ("127.0.0.1", port))
        assert transport.wait_input(lambda: len(got) == 3 and not transport.input_pending(), 5.0)
        # The link hears all of it; MAVSDK only the heartbeat (a datagram of withheld frames only is not passed).
        assert [name for name, *_ in got] == ["LOCAL_POSITION_NED", "HEARTBEAT", "LOCAL_POSITION_NED"]
        assert sink.passed == [heartbeat]
        assert transport.received[(1, LOCAL_POSITION_NED)] == 2 and transport.received[(1, HEARTBEAT)] == 1
    finally:
        vehicle.close()
        transport.close()


def _offline_link():
    """A PX4 link that has not connected, with its loop-side state as connect() leaves it."""
    from uav_agent.autopilot.px4 import Px4Link

    link = Px4Link("udpin://127.0.0.1:1")
    link._sysid = 1
    link._loop = asyncio.get_running_loop()
    return link


def _sample(link, stamp_ms: int, altitude_m: float) -> None:
    link._dispatch("LOCAL_POSITION_NED", link.sysid, 1, (
        f'{{"time_boot_ms": {stamp_ms}, "x": 0.0, "y": 0.0, "z": {-altitude_m}, "vx": 0.0, "vy": 0.0, "vz": 0.0}}'))


def test_wait_until_takes_samples_in_stamp_order_however_many_arrived_together():
    async def scenario():
        link = _offline_link()
        _sample(link, 1000, 5.0)
        waiter = asyncio.ensure_future(link.wait_until(lambda s: s.altitude_m >= 9.5, 5.0, "climb"))
        await asyncio.sleep(0)
        # Three samples in one burst (a loaded machine): the first that qualifies is the answer,
        # not the newest.
        for stamp, alt in ((1100, 9.6), (1200, 9.8), (1300, 10.0)):
            _sample(link, stamp, alt)
        return await asyncio.wait_for(waiter, 5.0)

    reached = asyncio.run(scenario())
    assert reached.time_boot_ms == 1100


def test_state_waits_wake_on_the_message_that_changes_the_state():
    async def scenario():
        link = _offline_link()
        waiter = asyncio.ensure_future(link.until_state(lambda: link.armed, 5.0, "armed"))
        await asyncio.sleep(0)
        assert not waiter.done()
        _armed_heartbeat(link)
        for _ in range(8):
            await asyncio.sleep(0)
        return waiter.done()

    assert asyncio.run(scenario())
    async def never():
        await _offline_link().until_state(lambda: False, 0.05, "never armed")

    from uav_agent.autopilot import AutopilotTimeout
    with pytest.raises(AutopilotTimeout, match="never armed"):
        asyncio.run(never())


def _armed_heartbeat(link) -> None:
    link._dispatch("HEARTBEAT", 1, 1, f'{{"autopilot": {mavlink.MAV_AUTOPILOT_PX4}, '
                                      f'"base_mode": {mavlink.MAV_MODE_FLAG_SAFETY_ARMED}, "custom_mode": 0}}')


def _attitude(link, stamp_ms: int) -> None:
    link._dispatch("ATTITUDE", link.sysid, 1, f'{{"time_boot_ms": {stamp_ms}, "yaw": 0.0}}')


def _ack(link, command: int, result: int, target_system: int = 245) -> None:
    link._dispatch("COMMAND_ACK", link.sysid, 1,
                   f'{{"command": {command}, "result": {result}, "target_system": {target_system}}}')


async def _turns(n: int = 8) -> None:
    for _ in range(n):
        await asyncio.sleep(0)


def test_a_command_is_repeated_on_the_vehicles_clock_not_the_wall_clock():
    """A lockstep vehicle answers only as it steps; however long this machine takes for a step, the
    command goes out once until the vehicle's own clock has run a second without an answer (MAVSDK's
    sender repeated it after 0.5 s of the wall clock: a second NAV_TAKEOFF in a loaded run)."""
    from uav_agent.autopilot.requests import RETRY_VEHICLE_MS

    async def scenario():
        link = _offline_link()
        sent = []
        link.send_message = lambda name, fields: sent.append((name, fields))
        _attitude(link, 5000)
        call = asyncio.ensure_future(link.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, *([float("nan")] * 7)))
        await _turns()
        assert [f["confirmation"] for _, f in sent] == [0] and sent[0][1]["param7"] is None
        await asyncio.sleep(0.7)                       # the wall clock runs, the vehicle's does not
        _attitude(link, 5000 + RETRY_VEHICLE_MS - 1)
        # another ground station's answer
        _ack(link, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED, target_system=200)
        await _turns()
        assert len(sent) == 1 and not call.done()
        _attitude(link, 5000 + RETRY_VEHICLE_MS)      # a whole second of the vehicle's clock: lost
        await _turns()
        assert [f["confirmation"] for _, f in sent] == [0, 1]
        _ack(link, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED)
        result = await asyncio.wait_for(call, 2.0)
        return result, link.requests_unanswered()

    assert asyncio.run(scenario()) == (mavlink.MAV_RESULT_ACCEPTED, False)


def test_a_command_in_progress_is_not_repeated_and_its_final_answer_counts():
    from uav_agent.autopilot import AutopilotError

    async def scenario():
        link = _offline_link()
        sent = []
        link.send_message = lambda name, fields: sent.append(fields)
        _attitude(link, 0)
        call = asyncio.ensure_future(link.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        await _turns()
        _ack(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_IN_PROGRESS)
        _attitude(link, 3000)
        await _turns()
        assert len(sent) == 1 and not call.done()
        _ack(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)   # final
        await asyncio.wait_for(call, 2.0)

    with pytest.raises(AutopilotError, match="TEMPORARILY_REJECTED"):
        asyncio.run(scenario())


def test_wait_until_from_a_given_stamp_ignores_how_many_samples_are_in_already():
    """After awaiting an answer, the newest sample depends on how much of that step MAVSDK has handed
    over; a wait from a given stamp finds the same sample however many are in."""
    async def scenario(samples_in: int):
        link = _offline_link()
        for k in range(samples_in):
            _sample(link, 1000 + 100 * k, 9.0 + 0.5 * k)
        waiter = asyncio.ensure_future(link.wait_until(lambda s: s.altitude_m >= 9.5, 5.0, "climb", after_ms=1000))
        await _turns()
        for k in range(samples_in, 4):
            _sample(link, 1000 + 100 * k, 9.0 + 0.5 * k)
        return (await asyncio.wait_for(waiter, 5.0)).time_boot_ms

    assert asyncio.run(scenario(1)) == asyncio.run(scenario(4)) == 1100


def test_a_wait_for_the_vehicle_says_so_while_it_waits_and_answers_are_counted():
    """``Vehicle.call`` lets mission time pass at once for a call that waits on the vehicle (rather
    than holding every clock for a wall-clock grace first), and after a step waits for the call to
    take in an answer only when the step carried one: both rest on these two counts."""
    async def scenario():
        link = _offline_link()
        link.send_message = lambda name, fields: None
        before = link.vehicle_waits_started
        # A condition already true is no wait.
        await link.until_state(lambda: True, 1.0, "true")
        assert not link.waiting_for_vehicle(before)
        waiter = asyncio.ensure_future(link.until_state(lambda: link.armed, 5.0, "armed"))
        await _turns()
        waiting = link.waiting_for_vehicle(before)
        since_then = link.waiting_for_vehicle(link.vehicle_waits_started)   # a wait begun earlier: not ours
        _armed_heartbeat(link)
        await asyncio.wait_for(waiter, 2.0)
        after = link.waiting_for_vehicle(before)
        heard = link.answers_heard()
        _attitude(link, 0)
        call = asyncio.ensure_future(link.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        await _turns()
        _ack(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED)
        await asyncio.wait_for(call, 2.0)
        return waiting, since_then, after, link.answers_heard() - heard

    assert asyncio.run(scenario()) == (True, False, False, 1)


def test_a_closed_link_drops_what_was_queued_and_refuses_to_send():
    """Telemetry queued before close() is not dispatched after it (its hooks would answer on a link
    that is gone: a setpoint stream once raised in every agent at the mission's end), and a send
    says the link is closed."""
    from uav_agent.autopilot.types import AutopilotError

    async def scenario():
        link = _offline_link()
        _sample(link, 1000, 5.0)
        dispatched = []
        link._dispatch = lambda *item: dispatched.append(item)
        link._incoming.append(("LOCAL_POSITION_NED", link._sysid, 1, {"time_boot_ms": 1100}))
        await link.close()
        link._drain()
        with pytest.raises(AutopilotError, match="closed"):
            link.send_message("SET_POSITION_TARGET_LOCAL_NED", {"time_boot_ms": 0})
        return dispatched

    assert asyncio.run(scenario()) == []


def test_one_heartbeat_brings_the_link_up_when_the_system_id_is_known():
    # Before the mission clock starts a vehicle says nothing but its keepalive heartbeats: the one by
    # which MAVSDK finds the system must also be the one the link waits for (it waited for a second).
    import threading

    from uav_agent.autopilot import open_link
    from uav_agent.runner import LinkRunner

    port = _free_udp_port()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.settimeout(0.1)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    done = threading.Event()

    def answer_commands():   # the streams the PX4 link stops at connect: each COMMAND_LONG acked
        while not done.is_set():
            try:
                data, peer = vehicle.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            for msg in parser.parse_buffer(data) or ():
                if msg.get_type() == "COMMAND_LONG":
                    ack = mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
                                                 msg.get_srcComponent())
                    vehicle.sendto(ack.pack(mav), peer)

    link = open_link("px4", f"udpin://127.0.0.1:{port}", system_id=1, connect_timeout_s=3.0)
    runner = LinkRunner()
    answering = threading.Thread(target=answer_commands, daemon=True)
    answering.start()
    try:
        connecting = asyncio.run_coroutine_threadsafe(link.connect(), runner.loop)
        deadline = time.monotonic() + 5.0
        while link._transport is None and time.monotonic() < deadline:   # its socket is bound
            time.sleep(0.01)
        vehicle.sendto(mav.heartbeat_encode(*VEHICLE_HEARTBEAT).pack(mav), ("127.0.0.1", port))   # the only one
        connecting.result(10.0)
        assert link.sysid == 1
    finally:
        done.set()
        runner.call(link.close(), 5.0)
        runner.close()
        vehicle.close()


def _statustext(link, text: str) -> None:
    link._dispatch("STATUSTEXT", link.sysid, 1, f'{{"severity": 6, "text": "{text}"}}')


def test_a_failed_command_quotes_only_what_the_autopilot_said_after_it_went_out():
    """"Arming motors", said at arming, is no reason for a gimbal command that failed after the take-off
    (issue 21): only lines that came with or after the command are quoted."""
    from uav_agent.autopilot import AutopilotError

    async def scenario(said_after: str | None):
        link = _offline_link()
        link.send_message = lambda name, fields: None
        _attitude(link, 1000)
        _statustext(link, "Arming motors")
        call = asyncio.ensure_future(link.command_long(mavlink.MAV_CMD_DO_MOUNT_CONTROL, -30.0))
        await _turns()
        if said_after:
            _statustext(link, said_after)
        _ack(link, mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_RESULT_FAILED)
        with pytest.raises(AutopilotError) as failed:
            await asyncio.wait_for(call, 2.0)
        return str(failed.value), link.recent_status()

    message, _ = asyncio.run(scenario(None))
    assert message.endswith("command 205 FAILED"), message
    message, _ = asyncio.run(scenario("Mount: no backend"))
    assert message.endswith("(autopilot said: Mount: no backend)"), message


def test_without_a_mark_only_the_last_second_of_the_vehicles_clock_is_quoted():
    async def scenario():
        link = _offline_link()
        _attitude(link, 1000)
        _statustext(link, "Arming motors")
        _attitude(link, 5000)
        _statustext(link, "Crash: Disarming")
        return link.recent_status()

    assert asyncio.run(scenario()) == " (autopilot said: Crash: Disarming)"
