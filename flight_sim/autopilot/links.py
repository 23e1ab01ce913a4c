"""UDP links on loopback and the .tlog writer.

A link binds 127.0.0.1:<bind_port> and sends to 127.0.0.1:<remote_port> (PX4 SITL's convention: the
vehicle listens on 14580+i and sends to 14540+i) and to whoever else has spoken to it recently.
Link health is a wall-clock matter; nothing here reads the simulation clock.

Packets can be queued and sent several to a datagram (``queue`` then ``flush``): MAVLink parsers
(MAVSDK, pymavlink, QGroundControl) read a datagram as a byte stream, and one sendto per physics frame
instead of one per packet saves most of what the link costs.
"""

from __future__ import annotations

import select
import socket
import struct
import time

LOOPBACK = "127.0.0.1"
PEER_TIMEOUT_S = 10.0
# Below a 1500-byte Ethernet MTU less IP and UDP headers, so a link that leaves loopback never
# fragments; a MAVLink 2 frame is at most 280 bytes, so each datagram still carries several.
MAX_DATAGRAM = 1400


class UdpLink:
    def __init__(self, bind_port: int, remote_port: int | None, name: str = ""):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sock.bind((LOOPBACK, bind_port))
        self.sock.setblocking(False)
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)
        self.remote = (LOOPBACK, remote_port) if remote_port else None
        self.peers: dict[tuple[str, int], float] = {}
        self._targets: list[tuple[str, int]] = [self.remote] if self.remote else []
        self.bytes_in = self.bytes_out = self.errors = 0
        self.last_rx_wall = 0.0
        self._queued: list[bytes] = []
        self._queued_len = 0

    def recv(self, max_packets: int = 256) -> list[bytes]:
        # Mostly nothing is waiting: asking costs a fraction of a failed recvfrom of a 64 KiB buffer.
        if not self._poll.poll(0):
            return []
        out = []
        for _ in range(max_packets):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:          # ICMP port-unreachable from an absent listener: not fatal
                continue
            self.bytes_in += len(data)
            now = time.monotonic()
            self.last_rx_wall = now
            if addr not in self.peers and addr != self.remote:
                self.peers[addr] = now
                self._rebuild()
            else:
                self.peers[addr] = now
            out.append(data)
        return out

    def _rebuild(self) -> None:
        now = time.monotonic()
        for a in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT_S]:
            del self.peers[a]
        self._targets = ([self.remote] if self.remote else []) + [a for a in self.peers if a != self.remote]

    def send(self, buf: bytes) -> None:
        for addr in self._targets:
            try:
                self.sock.sendto(buf, addr)
                self.bytes_out += len(buf)
            except OSError:
                self.errors += 1

    def queue(self, buf: bytes) -> None:
        """Send ``buf`` with the next ``flush``, after everything queued before it."""
        if self._queued_len + len(buf) > MAX_DATAGRAM and self._queued:
            self.flush()
        self._queued.append(buf)
        self._queued_len += len(buf)

    def flush(self) -> None:
        if self._queued:
            buf = b"".join(self._queued)
            self._queued.clear()
            self._queued_len = 0
            self.send(buf)

    def expire_peers(self) -> None:
        if self.peers:
            self._rebuild()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class Tlog:
    """MAVLink telemetry log: each packet prefixed by its time as a big-endian uint64 of Unix
    microseconds (MAVProxy's format, read by MAVExplorer, pymavlink and QGroundControl)."""

    def __init__(self, path):
        self.path = path
        self.f = open(path, "wb", buffering=1 << 16)
        self._pack = struct.Struct(">Q").pack

    def write(self, unix_usec: int, buf: bytes) -> None:
        if self.f is not None:
            self.f.write(self._pack(unix_usec))
            self.f.write(buf)

    def flush(self) -> None:
        if self.f is not None:
            self.f.flush()

    def erase(self) -> None:
        """Empty the log (LOG_ERASE); what is written next starts it again."""
        if self.f is not None:
            self.f.flush()
            self.f.seek(0)
            self.f.truncate()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None
