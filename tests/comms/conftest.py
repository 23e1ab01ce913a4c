"""Shared fixtures of the comms tests: a free loopback port per test, a router and its clients."""

import socket

import pytest

from comms.session import open_client, open_router


def free_port() -> int:
    # The OS hands out a port nobody holds now; tests of other engineers on this machine use their own.
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def port():
    return free_port()


@pytest.fixture
def zenoh_net(port):
    """A router and a factory of clients connected to it; everything is closed afterwards."""
    sessions = [open_router(port)]

    def client():
        s = open_client(port)
        sessions.append(s)
        return s

    yield sessions[0], client
    for s in reversed(sessions):
        s.close()


def wait_matching(session, key: str, timeout_s: float = 10.0) -> None:
    """Block until a subscriber for ``key`` is known to ``session`` (a put before that is lost)."""
    import time

    pub = session.declare_publisher(key)
    deadline = time.monotonic() + timeout_s
    try:
        while not pub.matching_status.matching:
            assert time.monotonic() < deadline, f"no subscriber for {key} within {timeout_s} s"
            time.sleep(0.01)
    finally:
        pub.undeclare()
