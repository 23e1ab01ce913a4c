"""Several MAVLink packets to a UDP datagram: each datagram stays under MAX_DATAGRAM, the packets keep
their order, pymavlink decodes every one of them, and the tlog still has each packet on its own."""

from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from d3arc.config import Config  # noqa: E402
from flight_sim.autopilot.links import LOOPBACK, MAX_DATAGRAM, UdpLink  # noqa: E402
from flight_sim.sim import Ports, Simulation  # noqa: E402

from ..conftest import FlatWorld  # noqa: E402

PORT = 27740


def _receiver(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind((LOOPBACK, port))
    s.settimeout(0.5)
    return s


def _datagrams(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(65535))
        except socket.timeout:
            return out


def _packets(data: bytes) -> list[bytes]:
    p = mavlink.MAVLink(None)
    return [m.get_msgbuf() for m in p.parse_buffer(data) or ()]


def test_queue_splits_in_order_under_the_limit():
    rx = _receiver(PORT + 90)
    link = UdpLink(PORT + 91, PORT + 90)
    try:
        packets = [bytes([i]) * 280 for i in range(12)]
        for p in packets:
            link.queue(p)
        link.flush()
        got = _datagrams(rx)
        assert all(len(d) <= MAX_DATAGRAM for d in got)
        assert len(got) == -(-12 * 280 // (MAX_DATAGRAM // 280 * 280))
        assert b"".join(got) == b"".join(packets)
        assert link.bytes_out == 12 * 280
    finally:
        link.close()
        rx.close()


def test_batched_stream_decodes_in_order_like_the_tlog(tmp_path):
    raw = _receiver(PORT)                       # the API link's peer, read datagram by datagram
    gcs = mavutil.mavlink_connection(f"udpin:{LOOPBACK}:{PORT + 80}", dialect="ardupilotmega")
    sim = Simulation(Config(), 1, world=FlatWorld(0.0), ports=Ports(PORT, PORT + 40, PORT + 80, PORT + 60),
                     tlog_dir=tmp_path)
    try:
        sim.step_until(6.0)
        sent = sim.endpoints[0].mav.total_packets_sent
    finally:
        sim.close()
    try:
        datagrams = _datagrams(raw)
        assert datagrams and all(len(d) <= MAX_DATAGRAM for d in datagrams)
        assert max(len(_packets(d)) for d in datagrams) > 1
        wire = [p for d in datagrams for p in _packets(d)]

        tlog = mavutil.mavlink_connection(str(tmp_path / "vehicle1.tlog"), dialect="ardupilotmega")
        logged, stamps = [], []
        while (m := tlog.recv_msg()) is not None:
            logged.append(m.get_msgbuf())
            stamps.append(m._timestamp)
        assert len(logged) == sent and wire == logged
        assert stamps == sorted(stamps)

        decoded = []
        while (m := gcs.recv_match(blocking=True, timeout=0.5)) is not None:
            decoded.append(m.get_msgbuf())
        assert decoded == logged
    finally:
        raw.close()
        gcs.close()
