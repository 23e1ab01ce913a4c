"""Zenoh sessions for the stack: loopback by default, explicit endpoints, no multicast scouting.

Topology. One process runs a *router* (normally flight-sim, which also hosts the time master; or
``python -m comms.session``); every other process is a *client* of it. Clients never link to each other, so
there is nothing for gossip to discover and no interface other than the ones named here is used.
A peer-to-peer mesh is possible (``mode="peer"``) but then every peer needs its own loopback listen
endpoint: without gossip, peers do not relay for each other.

Several hosts: point clients at the router's address with ``D3ARC_ZENOH_CONNECT`` (comma separated
endpoints, e.g. ``tcp/10.0.0.1:7447``) and give the router ``D3ARC_ZENOH_LISTEN``; TLS, authentication
and access control come from a json5 file named by ``D3ARC_ZENOH_CONFIG`` (see README.md), or in code
from ``TlsFiles`` (mutual TLS on ``tls/`` endpoints) and ``fleet_access_control`` (which node may put and
subscribe where, by the common name of its certificate).
"""

from __future__ import annotations

import json
import logging
import os
import threading
from dataclasses import dataclass, field

import zenoh

DEFAULT_PORT = 7447
LOOPBACK = "127.0.0.1"

log = logging.getLogger("comms.session")


def loopback_endpoint(port: int = DEFAULT_PORT) -> str:
    return f"tcp/{LOOPBACK}:{port}"


def tls_endpoint(port: int = DEFAULT_PORT, host: str = LOOPBACK) -> str:
    return f"tls/{host}:{port}"


def _env_endpoints(name: str) -> list[str] | None:
    raw = os.environ.get(name, "").strip()
    return [e.strip() for e in raw.split(",") if e.strip()] or None


@dataclass(frozen=True)
class SessionSpec:
    """What a Zenoh session listens on and connects to.

    ``extra`` holds further json5 settings by dotted path (e.g. ``{"transport/link/tls/root_ca_certificate":
    "/etc/d3arc/ca.pem"}``), which is how TLS and access control are switched on without code changes.
    """

    mode: str = "client"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    extra: dict = field(default_factory=dict)

    def to_config(self) -> zenoh.Config:
        # A deployment's TLS, authentication and access-control settings live in a json5 file named by
        # D3ARC_ZENOH_CONFIG; what this spec says (mode, endpoints, scouting) is laid over it.
        base = os.environ.get("D3ARC_ZENOH_CONFIG", "").strip()
        conf = zenoh.Config.from_file(base) if base else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        # Gossip would make clients and peers try every address a router advertises; with explicit
        # endpoints it has nothing to add and could reach beyond loopback.
        conf.insert_json5("scouting/gossip/enabled", "false")
        # With neither, there is nothing to scout for: without this a router's open waits zenoh's
        # default 500 ms before it returns (every mission's start-up waited for it).
        conf.insert_json5("scouting/delay", "0")
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        for path, value in self.extra.items():
            conf.insert_json5(path, json.dumps(value))
        return conf


@dataclass(frozen=True)
class TlsFiles:
    """One node's PEM files for mutual TLS: the fleet's root CA (``ca``), the node's certificate
    (``cert``, signed by it; its subject common name is who the node is to the router's access control,
    ``node_common_name``) and private key (``key``). A router's certificate must name the address
    clients connect to (a subject alternative name, e.g. IP 127.0.0.1): clients verify it."""

    ca: str
    cert: str
    key: str

    def router_settings(self) -> dict:
        # enable_mtls: a client that shows no certificate signed by ``ca`` is refused at the handshake.
        return {"transport/link/tls/root_ca_certificate": self.ca, "transport/link/tls/listen_certificate": self.cert,
                "transport/link/tls/listen_private_key": self.key, "transport/link/tls/enable_mtls": True}

    def client_settings(self) -> dict:
        return {"transport/link/tls/root_ca_certificate": self.ca, "transport/link/tls/connect_certificate": self.cert,
                "transport/link/tls/connect_private_key": self.key, "transport/link/tls/enable_mtls": True}


def node_common_name(node: str) -> str:
    """The certificate common name of a node id: ``uav/1`` -> ``uav1.d3arc``, ``rc`` -> ``rc.d3arc``."""
    return node.replace("/", "") + ".d3arc"


OBSERVER = "observer"   # the subject of ``d3arc run``'s own client (the clock watch, an operator's stop)


def fleet_access_control(keys, robots: int, nodes_with_certs: tuple[str, ...] | None = None) -> dict:
    """The router's ``access_control`` settings for a mission (``keys``: its ``comms.keys.Keys``): everything
    is denied but what each certified node needs. A robot puts only on its own ``radio/tx`` and
    ``clock/req`` keys and hears only its own ``radio/rx``, its grants, the clock, the control key and
    presence, and asks only its own camera; the RC also puts on the control key (the mission's end);
    the observer may stop the mission and leave the clock for a dead agent. The router's own session
    (flight-sim: the shaper, the time master, the cameras) is not a remote and is not filtered."""
    from .keys import RC, uav_node   # keys imports nothing of this module; kept local all the same

    nodes = nodes_with_certs or (RC, *(uav_node(i) for i in range(robots)), OBSERVER)
    rules, subjects, policies = [], [], []

    def rule(rid, flow, messages, key_exprs):
        rules.append({"id": rid, "permission": "allow", "flows": [flow], "messages": messages,
                      "key_exprs": key_exprs})
        return rid

    for node in nodes:
        if node == OBSERVER:
            puts, hears, camera = [keys.control(), keys.clock_requests()], [keys.clock()], []
        else:
            puts = [keys.radio_tx(node), keys.clock_request(node)] + ([keys.control()] if node == RC else [])
            hears = [keys.radio_rx(node), keys.clock_grant(node), keys.clock(), keys.control()]
            i = node[4:] if node.startswith("uav/") else None
            camera = [keys.frames(int(i))] if i is not None else []
        # Whoever puts also hears of the subscribers of its keys (its publishers' matching status, and
        # a client's write-side filtering), the router's own on every sender's keys included; whoever
        # queries, of the queryable.
        listeners = [*puts, keys.radio_tx_all(), keys.clock_requests()]
        own = [rule(f"{node}-put", "ingress", ["put"], puts),
               rule(f"{node}-listeners", "egress", ["declare_subscriber"], listeners),
               rule(f"{node}-subscribe", "ingress", ["declare_subscriber"], hears),
               rule(f"{node}-hear", "egress", ["put"], hears)]
        if node != OBSERVER:
            own += [rule(f"{node}-presence", "ingress", ["liveliness_token"], [keys.presence(node)]),
                    rule(f"{node}-watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"],
                         [keys.all_presence()]),
                    rule(f"{node}-others", "egress", ["liveliness_token", "reply"], [keys.all_presence()])]
        if camera:
            own += [rule(f"{node}-camera", "ingress", ["query"], camera),
                    rule(f"{node}-frames", "egress", ["reply", "declare_queryable"], camera)]
        subjects.append({"id": node, "cert_common_names": [node_common_name(node)]})
        policies.append({"rules": own, "subjects": [node]})
    return {"access_control/enabled": True, "access_control/default_permission": "deny",
            "access_control/rules": rules, "access_control/subjects": subjects, "access_control/policies": policies}


def router_tls_spec(port: int, files: TlsFiles, access_control: dict | None = None,
                    host: str = LOOPBACK) -> SessionSpec:
    """A router on ``tls/<host>:<port>`` that admits only clients with a certificate of ``files.ca``,
    filtered by ``access_control`` (``fleet_access_control``) when given."""
    return SessionSpec(mode="router", listen=(tls_endpoint(port, host),),
                       extra={**files.router_settings(), **(access_control or {})})


def client_tls_spec(port: int, files: TlsFiles, host: str = LOOPBACK, **extra) -> SessionSpec:
    """A client of the TLS router on ``host:port``, showing ``files.cert``."""
    spec = client_spec(port, **{**files.client_settings(), **extra})
    return SessionSpec(mode="client", connect=(tls_endpoint(port, host),), extra=spec.extra)


def router_spec(port: int = DEFAULT_PORT, **extra) -> SessionSpec:
    listen = _env_endpoints("D3ARC_ZENOH_LISTEN") or [loopback_endpoint(port)]
    return SessionSpec(mode="router", listen=tuple(listen), extra=extra)


# A client started before its router (every role that ``d3arc run`` starts next to flight-sim, or one
# started by hand first) keeps trying for this long, every 0.1-0.5 s, instead of failing at once.
CLIENT_CONNECT_WAIT_S = 30.0
CLIENT_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}


def client_spec(port: int = DEFAULT_PORT, **extra) -> SessionSpec:
    connect = _env_endpoints("D3ARC_ZENOH_CONNECT") or [loopback_endpoint(port)]
    extra = {"connect/timeout_ms": int(CLIENT_CONNECT_WAIT_S * 1000), "connect/retry": CLIENT_RETRY, **extra}
    return SessionSpec(mode="client", connect=tuple(connect), extra=extra)


_open_sessions: list[zenoh.Session] = []
_open_sessions_lock = threading.Lock()


def _close_open_sessions() -> None:
    with _open_sessions_lock:
        sessions, _open_sessions[:] = list(_open_sessions), []
    for session in sessions:
        try:
            session.close()
        except Exception:  # noqa: BLE001 - exiting anyway; say what failed
            log.exception("closing a Zenoh session at exit failed")


threading._register_atexit(_close_open_sessions)


def open_session(spec: SessionSpec) -> zenoh.Session:
    """Open a session that is closed when the interpreter exits, if its owner has not closed it.

    zenoh-python runs each callback subscriber's callbacks on a non-daemon Python thread that lives
    until the subscriber is undeclared (eclipse-zenoh/zenoh-python#434). A process that exits, or
    crashes, with one still declared would hang in ``threading._shutdown`` forever, so the session is
    closed just before Python joins its threads (``threading._register_atexit``, the hook
    concurrent.futures uses; ``atexit`` runs only after the join).
    """
    session = zenoh.open(spec.to_config())
    with _open_sessions_lock:
        # Sessions the owner already closed are dropped here, so a long-lived process keeps none.
        _open_sessions[:] = [s for s in _open_sessions if not s.is_closed()]
        _open_sessions.append(session)
    return session


def open_router(port: int = DEFAULT_PORT) -> zenoh.Session:
    """A router session: the process that hosts it is the hub every client connects to."""
    return open_session(router_spec(port))


def open_client(port: int = DEFAULT_PORT) -> zenoh.Session:
    """A client session of the router on ``port`` (loopback unless ``D3ARC_ZENOH_CONNECT`` says otherwise),
    waiting up to ``CLIENT_CONNECT_WAIT_S`` for the router to come up."""
    spec = client_spec(port)
    try:
        return open_session(spec)
    except zenoh.ZError as exc:
        raise ConnectionError(f"no Zenoh router at {', '.join(spec.connect)} within {CLIENT_CONNECT_WAIT_S:g} s "
                              f"(is `flight-sim --lockstep`, or `python -m comms.session`, running?): {exc}") from exc


def declare_presence(session: zenoh.Session, presence_key: str) -> zenoh.LivelinessToken:
    """Announce this process (``Keys.presence(node)``) until the token is undeclared or the process dies."""
    return session.liveliness().declare_token(presence_key)


def present(session: zenoh.Session, presence_pattern: str, timeout_s: float = 1.0) -> list[str]:
    """The presence keys alive now under ``presence_pattern`` (e.g. ``Keys.all_presence()``)."""
    return sorted(str(r.result.key_expr) for r in session.liveliness().get(presence_pattern, timeout=timeout_s)
                  if r.ok is not None)


def watch_presence(session: zenoh.Session, presence_pattern: str, on_change) -> zenoh.Subscriber:
    """Call ``on_change(key, alive)`` whenever a presence token appears or goes (a process ended or
    lost its link); tokens alive at the time of the call are reported as they are discovered."""
    def cb(sample):
        try:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
        except Exception:  # a watcher's bug must not reach Zenoh's thread
            import logging
            logging.getLogger("comms.session").exception("presence watcher raised")
    return session.liveliness().declare_subscriber(presence_pattern, cb, history=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m comms.session --zenoh-port P``: run a bare router (a ground station's, or for tests)."""
    import argparse
    import signal
    import threading

    ap = argparse.ArgumentParser(prog="python -m comms.session", description="Run a Zenoh router for the stack")
    ap.add_argument("--zenoh-port", "--port", dest="port", type=int, default=DEFAULT_PORT,
                    help="loopback port (D3ARC_ZENOH_LISTEN overrides)")
    args = ap.parse_args(argv)
    spec = router_spec(args.port)
    session = open_session(spec)
    print(f"router listening on {', '.join(spec.listen)}", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    done.wait()
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
