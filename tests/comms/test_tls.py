"""Zenoh over mutual TLS with access control, on loopback, with certificates this test makes: certified
clients exchange messages through the router; a client without a certificate of the fleet's CA is
refused; a robot's client may put on its own keys only (robot 0's state or a MissionControl from robot 1
never arrives) and hears only its own."""

from __future__ import annotations

import datetime
import ipaddress
import threading
import time

import pytest

from comms.keys import Keys
from comms.messages import MissionControl, RadioEnvelope, decode
from comms.session import (SessionSpec, TlsFiles, client_tls_spec, fleet_access_control, node_common_name,
                           open_session, router_tls_spec, tls_endpoint)
from .conftest import wait_matching

x509 = pytest.importorskip("cryptography.x509")
from cryptography.hazmat.primitives import hashes, serialization  # noqa: E402
from cryptography.hazmat.primitives.asymmetric import ec  # noqa: E402
from cryptography.x509.oid import NameOID  # noqa: E402

KEYS = Keys("tlstest")
REFUSED_WITHIN_MS = 1500   # how long a refused client keeps trying before its open fails


def _name(cn: str):
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(path, key, cert) -> tuple[str, str]:
    key_path, cert_path = path.parent / f"{path.name}-key.pem", path.parent / f"{path.name}.pem"
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return str(cert_path), str(key_path)


class Ca:
    def __init__(self, folder, name: str):
        self.folder, self.name = folder, name
        self.key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        self.cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(_name(name))
                     .public_key(self.key.public_key()).serial_number(x509.random_serial_number())
                     .not_valid_before(now - datetime.timedelta(hours=1)).not_valid_after(now + datetime.timedelta(days=1))
                     .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
                     .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                  content_commitment=False, key_encipherment=False,
                                                  data_encipherment=False, key_agreement=False, encipher_only=False,
                                                  decipher_only=False), critical=True)
                     .sign(self.key, hashes.SHA256()))
        self.path, _ = _write(folder / name, self.key, self.cert)

    def issue(self, cn: str) -> TlsFiles:
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        # The address clients dial is in every certificate: the router's is verified against it.
        san = x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))])
        cert = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(hours=1)).not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(san, critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .sign(self.key, hashes.SHA256()))
        cert_path, key_path = _write(self.folder / f"{self.name}-{cn}", key, cert)
        return TlsFiles(ca=self.path, cert=cert_path, key=key_path)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pki")
    fleet, rogue = Ca(folder, "fleet-ca"), Ca(folder, "rogue-ca")
    return {"router": fleet.issue("router.d3arc"), "rc": fleet.issue(node_common_name("rc")),
            "uav/1": fleet.issue(node_common_name("uav/1")), "rogue": rogue.issue(node_common_name("uav/1")),
            "fleet_ca": fleet.path}


@pytest.fixture
def net(pki, port):
    sessions = [open_session(router_tls_spec(port, pki["router"], fleet_access_control(KEYS, robots=2)))]

    def client(files: TlsFiles):
        s = open_session(client_tls_spec(port, files))
        sessions.append(s)
        return s

    yield sessions[0], client
    for s in reversed(sessions):
        s.close()


class Heard:
    """What one subscriber heard, and a wait for a marker."""

    def __init__(self, session, key: str):
        self.got: list[tuple[str, object]] = []
        self._cond = threading.Condition()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        with self._cond:
            self.got.append((str(sample.key_expr), decode(sample.payload.to_bytes())))
            self._cond.notify_all()

    def wait_for(self, key: str, timeout_s: float = 10.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: any(k == key for k, _ in self.got), timeout_s)

    def keys(self) -> set[str]:
        with self._cond:
            return {k for k, _ in self.got}


def envelope(src: str, dest: str) -> bytes:
    return RadioEnvelope(src=src, dest=dest, seq=1, topic="state", payload=b"", sent_at_s=1.0).encode()


def test_certified_clients_exchange_messages_over_tls(net, pki):
    router, client = net
    rc, uav1 = client(pki["rc"]), client(pki["uav/1"])
    at_router = Heard(router, KEYS.radio_tx_all())         # flight-sim's shaper, on the router
    at_uav1 = Heard(uav1, KEYS.control())
    wait_matching(rc, KEYS.control())
    wait_matching(uav1, KEYS.radio_tx("uav/1"))
    uav1.put(KEYS.radio_tx("uav/1"), envelope("uav/1", "rc"))
    end = MissionControl(command="terminate", mission=KEYS.mission, reason="done", success=True)
    rc.put(KEYS.control(), end.encode())                  # client -> router -> client
    assert at_router.wait_for(KEYS.radio_tx("uav/1")) and at_uav1.wait_for(KEYS.control())
    assert at_uav1.got == [(KEYS.control(), end)]


def test_a_client_without_a_fleet_certificate_is_refused(net, pki, port):
    router, client = net
    quick = {"connect/timeout_ms": REFUSED_WITHIN_MS}
    no_cert = SessionSpec(mode="client", connect=(tls_endpoint(port),),
                          extra={"transport/link/tls/root_ca_certificate": pki["fleet_ca"], **quick})
    for spec in (no_cert, client_tls_spec(port, pki["rogue"], **quick)):
        t0 = time.monotonic()
        with pytest.raises(Exception):
            open_session(spec).close()
        assert time.monotonic() - t0 < 30
    # The router still serves a certified client afterwards.
    assert client(pki["rc"]).info.zid() is not None


def test_a_robot_may_put_on_its_own_keys_only_and_hears_only_its_own(net, pki):
    router, client = net
    uav1 = client(pki["uav/1"])
    at_router = Heard(router, f"{KEYS.root}/**")
    # Put in this order on one session, which Zenoh keeps: when the last (allowed) put has arrived, the
    # denied ones before it would have too.
    uav1.put(KEYS.radio_tx("uav/0"), envelope("uav/0", "rc"))        # robot 0's state, forged by robot 1
    uav1.put(KEYS.clock_request("uav/0"), b"forged")
    stop = MissionControl(command="stop", mission=KEYS.mission, reason="robot 1 says so")
    uav1.put(KEYS.control(), stop.encode())                          # only the RC and the operator may
    uav1.put(KEYS.radio_tx("uav/1"), envelope("uav/1", "rc"))        # its own key
    assert at_router.wait_for(KEYS.radio_tx("uav/1"))
    uav1.put(KEYS.clock_request("uav/1"), b"own")
    assert at_router.wait_for(KEYS.clock_request("uav/1"))
    assert at_router.keys() == {KEYS.radio_tx("uav/1"), KEYS.clock_request("uav/1")}

    # Egress: it cannot subscribe to robot 0's radio; its own arrives. (The router's own subscriber goes
    # first: it would match the router's puts itself.)
    at_router.sub.undeclare()
    theirs = Heard(uav1, KEYS.radio_rx("uav/0"))
    own = Heard(uav1, KEYS.radio_rx("uav/1"))
    wait_matching(router, KEYS.radio_rx("uav/1"))
    router.put(KEYS.radio_rx("uav/0"), envelope("rc", "uav/0"))
    router.put(KEYS.radio_rx("uav/1"), envelope("rc", "uav/1"))
    assert own.wait_for(KEYS.radio_rx("uav/1"))
    assert theirs.got == []
