"""Free loopback ports for one mission, picked per run so that runs and tests side by side do not meet:
the Zenoh router's TCP port and a block of 2N UDP ports for MAVLink (no GCS port)."""

from __future__ import annotations

import random
import socket
import time

from launcher.supervisor import Role


def _tcp_free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_block_free(first: int, count: int) -> bool:
    socks = []
    try:
        for port in range(first, first + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def pick_ports(robots: int, rng: random.Random | None = None, *, zenoh: int | None = None) -> dict[str, int]:
    """A free Zenoh router port (``zenoh`` when given) and a free block of 2N UDP ports: vehicle i sends to
    ``base + i`` (where its agent listens) and listens on ``listen + i``. The ephemeral range is avoided for
    the block, so that an outgoing connection of another program does not take a port between the check
    and the use."""
    rng = rng or random.Random()
    for _ in range(200):
        base = rng.randrange(20000, 32000 - 2 * robots)
        if _udp_block_free(base, 2 * robots):
            return {"zenoh": zenoh or _tcp_free_port(), "base": base, "listen": base + robots}
    raise RuntimeError("found no free block of UDP ports on 127.0.0.1 in 20000..32000")


def wait_listening(port: int, role: Role, timeout_s: float) -> bool:
    """True once something accepts TCP connections on loopback ``port``; False if ``role`` ends first
    or ``timeout_s`` wall seconds pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if role.process.poll() is not None:
            return False
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False
