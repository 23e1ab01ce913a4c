"""A UDP transport of the link's own under MAVSDK (its ``raw://`` connection), for ``udpin`` URLs.

Why: the lockstep time master lets a step pass only once the vehicle has applied everything the agent
sent before asking for time (docs/design.md#lockstep-traps;
flight_sim/mission_host.py's gate). The
agent tells it how far it got with the ``mavlink_seq`` note: the number of MAVLink packets its
MAVSDK instance has put on the wire, counted as the vehicle counts them (the 8-bit sequence number
unwrapped, starting at 0). Every packet leaves through :meth:`UdpRawTransport.send_packed`, where the
count is kept: MAVSDK's (its raw connection hands them to :meth:`_outgoing`) and the link's own, which
the link packs itself. Both carry the link's system and component ids, and a receiver unwraps one
sequence per source, so the transport gives each packet the next number of one sequence.

The same count only means something if no packet reaches the vehicle while it steps: a packet that
arrives in the middle of a grant is applied at whichever physics frame happens to read it. So while
the agent waits in the lockstep clock the transport *holds* what is sent (MAVSDK's heartbeats and
follow-ups, the link's retries and its PX4 setpoint stream) and lets it go at the next step boundary, just before
the agent's next time request counts it (:meth:`hold` / :meth:`release`, driven by
``motion.NotedClock``). Outside lockstep nothing is held.

The other way, the transport counts what it receives (packets by message id), decodes the messages
the link acts on for the link's listener (:meth:`listen`), hands MAVSDK the rest, and says whether
any datagram is still waiting in the socket (:meth:`input_pending`). In lockstep the vehicle has put
a step's datagrams into this socket before the step's grant goes out (loopback UDP is delivered
within ``sendto``), so once the socket is empty and the link has heard of every packet received,
the agent has seen everything the vehicle said up to the present: no wall-clock wait, however
loaded the machine (``motion.Vehicle.call``).

Semantics are those of MAVSDK's ``udpin://HOST:PORT``: bind, take datagrams from anyone, send to
whoever spoke last.
"""

from __future__ import annotations

import array
import collections
import fcntl
import hashlib
import logging
import select
import socket
import termios
import threading
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink_common

from d3arc.config.keys import signing_time

log = logging.getLogger("uav_agent.autopilot")

MAVLINK_V1_STX, MAVLINK_V2_STX = 0xFE, 0xFD


def parse_udpin(url: str) -> tuple[str, int] | None:
    """(host, port) of a ``udpin://HOST:PORT`` URL, None for any other kind of URL."""
    if not url.startswith("udpin://"):
        return None
    host, _, port = url[len("udpin://"):].rpartition(":")
    if not host or not port.isdigit():
        return None
    return host, int(port)


# Requests a vehicle answers (COMMAND_INT, COMMAND_LONG, PARAM_REQUEST_READ, PARAM_SET): the link counts
# those it starts, so that an agent can wait until MAVSDK's threads have really sent them.
REQUEST_IDS = frozenset({mavlink_common.MAVLINK_MSG_ID_COMMAND_INT, mavlink_common.MAVLINK_MSG_ID_COMMAND_LONG,
                         mavlink_common.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink_common.MAVLINK_MSG_ID_PARAM_SET})


def frames(data: bytes):
    """(start, end, sequence number, system id, message id) of each MAVLink frame in one buffer (v1 and
    v2; ``end`` may lie past the buffer for a truncated frame)."""
    i = 0
    while i + 6 <= len(data):
        stx, length = data[i], data[i + 1]
        if stx == MAVLINK_V2_STX and i + 10 <= len(data):
            end = i + 12 + length + (13 if data[i + 2] & 0x01 else 0)
            yield i, end, data[i + 4], data[i + 5], data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            i = end
        elif stx == MAVLINK_V1_STX:
            end = i + 8 + length
            yield i, end, data[i + 2], data[i + 3], data[i + 5]
            i = end
        else:
            i += 1  # not a frame start: MAVSDK hands whole frames, so this is only defensive


def packet_headers(data: bytes) -> list[tuple[int, int, int]]:
    """(sequence number, system id, message id) of each MAVLink packet in one buffer."""
    return [(seq, sysid, msgid) for _, _, seq, sysid, msgid in frames(data)]


# One decoded message as a listener gets it: (name, system id, component id, message id, fields); name
# and fields are None for a frame that could not be decoded (it is still counted as taken in).
Decoded = tuple[str | None, int, int, int, dict | None]


class FieldDecoder:
    """pymavlink's ``decode(frame).to_dict()`` for one MAVLink 2 frame, from pymavlink's own tables of the
    message (its struct layout, field order and array lengths, CRC_EXTRA), without building the message
    object: a quarter of the cost, for the telemetry every step brings. Messages with text fields, signed
    frames and anything that does not check out are left to pymavlink (:meth:`fields` returns None),
    which decodes them or says what is wrong."""

    def __init__(self):
        self._plans: dict[int, tuple | None] = {}

    def _plan(self, msgid: int):
        if msgid not in self._plans:
            cls = mavlink_common.mavlink_map.get(msgid)
            plan = None
            if cls is not None and not any(t.startswith("char") for t in cls.fieldtypes):
                lengths = cls.lengths
                fields = tuple((name, sum(lengths[:order]), lengths[order])
                               for name, order in zip(cls.fieldnames, cls.orders))
                plan = (cls.msgname, cls.crc_extra, cls.unpacker, fields)
            self._plans[msgid] = plan
        return self._plans[msgid]

    def fields(self, data: bytes, start: int, end: int, msgid: int) -> dict | None:
        if data[start] != MAVLINK_V2_STX or data[start + 2] & 0x01 or end > len(data) \
                or end - start != 12 + data[start + 1]:
            return None
        plan = self._plan(msgid)
        if plan is None:
            return None
        name, extra, unpacker, fields = plan
        if _x25(data, start + 1, end - 2, extra) != data[end - 2] | data[end - 1] << 8:
            return None
        payload = data[start + 10:end - 2]
        size = unpacker.size
        # MAVLink 2 drops the payload's trailing zeros; the layout wants them back.
        payload = payload + bytes(size - len(payload)) if len(payload) < size else payload[:size]
        t = unpacker.unpack(payload)
        out = {"mavpackettype": name}
        for field, tip, length in fields:
            out[field] = t[tip] if length == 1 else list(t[tip:tip + length])
        return out


def _x25(buf, begin: int, end: int, extra: int) -> int:
    """MAVLink's checksum (X.25) of ``buf[begin:end]`` and the message's CRC_EXTRA byte."""
    return mavlink_common.x25crc(bytes(buf[begin:end]) + bytes((extra,))).crc


class Signer:
    """MAVLink 2 signing of the frames one transport sends, MAVSDK's and the link's alike: one stream
    (link id 0, the link's system and component), so its timestamps must only increase; each is the
    wall clock's present or, for packets sent faster than 10 µs apart, one past the last."""

    def __init__(self, key: bytes, link_id: int = 0):
        self._key, self._link_id, self._last = bytes(key), link_id, 0

    def __repr__(self) -> str:   # never the key
        return "Signer()"

    def sign(self, frame: bytearray, crc_at: int, extra: int) -> bytes:
        """``frame`` (one unsigned MAVLink 2 frame) flagged signed, its checksum again, and signed."""
        frame[2] |= 0x01   # MAVLINK_IFLAG_SIGNED: part of the header, so of the checksum
        crc = _x25(frame, 1, crc_at, extra)
        frame[crc_at], frame[crc_at + 1] = crc & 0xFF, crc >> 8
        self._last = max(self._last + 1, signing_time())
        head = bytes(frame[:crc_at + 2]) + bytes((self._link_id,)) + self._last.to_bytes(6, "little")
        return head + hashlib.sha256(self._key + head).digest()[:6]


class UdpRawTransport:
    def __init__(self, mavsdk_raw, host: str, port: int, signing_key: bytes | None = None):
        self._mavsdk = mavsdk_raw
        self._signer = Signer(signing_key) if signing_key is not None else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.peer: tuple[str, int] | None = None
        self._lock = threading.Lock()
        self._last_seq: int | None = None
        self._sent = 0
        self._next_seq = 0         # the sequence number the next packet sent gets
        self._crc_extras: dict[int, int | None] = {}   # of messages the common dialect lacks
        self._held: list[bytes] | None = None
        self.requests_handed = 0   # REQUEST_IDS packets MAVSDK has handed over (held or sent)
        self.handed = collections.Counter()  # every packet MAVSDK has handed over, by message id
        self.received = collections.Counter()  # every packet received, by (system id, message id)
        # Held while a datagram is between the socket and MAVSDK or the listener, so that input_pending sees it.
        self._rx_lock = threading.Lock()
        self._rx_done = threading.Condition()   # notified after each datagram has been handed on
        self._closed = False
        self._listener: Callable[[list[Decoded]], None] | None = None
        self._listen_ids: frozenset[int] = frozenset()
        self._withhold_ids: frozenset[int] = frozenset()
        self._parser = mavlink_common.MAVLink(None)
        self._fields = FieldDecoder()
        self._handle = mavsdk_raw.subscribe_raw_bytes_to_be_sent(self._outgoing)
        self._thread = threading.Thread(target=self._incoming, name=f"mavlink-udp-{port}", daemon=True)
        self._thread.start()

    @property
    def packets_sent(self) -> int:
        """MAVLink packets put on the wire so far, counted as the receiver unwraps their sequence."""
        with self._lock:
            return self._sent

    def hold(self) -> None:
        """Keep what MAVSDK sends from now on until :meth:`release`."""
        with self._lock:
            if self._held is None:
                self._held = []

    def release(self, keep_holding: bool = False) -> int:
        """Send what was held (in order); with ``keep_holding`` go on holding. Returns :attr:`packets_sent`."""
        with self._lock:
            held, self._held = (self._held or []), ([] if keep_holding else None)
            for data in held:
                self._send(data)
            return self._sent

    def _outgoing(self, data: bytes) -> None:
        # MAVSDK's thread: what MAVSDK sends on its own (heartbeats, its requests at connect), and, for a
        # link without send_packed, everything.
        self.send_packed(data)

    def send_packed(self, data: bytes) -> None:
        """Send MAVLink packets packed elsewhere (the link's own, by pymavlink; MAVSDK's), numbered here.

        One sequence for everything this transport sends: MAVSDK's packets and the link's carry the
        same system and component ids, and a receiver (and the lockstep gate) unwraps one sequence per
        source. So each packet gets the next number here, and its checksum again."""
        with self._lock:
            data = self._renumber(data)
            ids = [m for _, _, m in packet_headers(data)]
            self.handed.update(ids)
            self.requests_handed += sum(1 for m in ids if m in REQUEST_IDS)
            if self._held is not None:
                self._held.append(data)
            else:
                self._send(data)

    def _renumber(self, data: bytes) -> bytes:
        out = bytearray(data)
        for start, end, _seq, _sysid, msgid in frames(data):
            if end > len(out):
                break
            v2 = out[start] == MAVLINK_V2_STX
            if v2 and out[start + 2] & 0x01:
                continue   # a signed packet: its signature covers the sequence number
            seq_at, crc_at = (start + 4, start + 10 + out[start + 1]) if v2 else (start + 2, start + 6 + out[start + 1])
            extra = self._crc_extra(msgid, out, start, crc_at)
            if extra is None:
                continue
            out[seq_at] = self._next_seq & 0xFF
            self._next_seq += 1
            crc = _x25(out, start + 1, crc_at, extra)
            out[crc_at], out[crc_at + 1] = crc & 0xFF, crc >> 8
        return bytes(out) if self._signer is None else self._sign(bytes(out))

    def _sign(self, data: bytes) -> bytes:
        """Every frame of ``data`` signed (after numbering: the signature covers the sequence number).
        A frame that cannot be (MAVLink 1, a message without a known CRC_EXTRA) goes unsigned, and a
        vehicle with signing on drops it."""
        out = []
        for start, end, _seq, _sysid, msgid in frames(data):
            frame = bytearray(data[start:end])
            crc_at = 10 + frame[1] if frame[0] == MAVLINK_V2_STX else -1
            entry = mavlink_common.mavlink_map.get(msgid)
            extra = entry.crc_extra if entry is not None else self._crc_extras.get(msgid)
            if crc_at < 0 or frame[2] & 0x01 or extra is None or end > len(data):
                log.debug("MAVLink message %d sent unsigned", msgid)
                out.append(bytes(frame))
                continue
            out.append(self._signer.sign(frame, crc_at, extra))
        return b"".join(out)

    def _crc_extra(self, msgid: int, buf: bytearray, start: int, crc_at: int) -> int | None:
        """The CRC_EXTRA of ``msgid``: from the common dialect, or, for a message it lacks (MAVSDK may
        speak another dialect's), the one value that gives the packet the checksum it came with."""
        entry = mavlink_common.mavlink_map.get(msgid)
        if entry is not None:
            return entry.crc_extra
        if msgid in self._crc_extras:
            return self._crc_extras[msgid]
        sent = buf[crc_at] | buf[crc_at + 1] << 8
        found = next((e for e in range(256) if _x25(buf, start + 1, crc_at, e) == sent), None)
        if found is None:
            log.warning("MAVLink message %d: no CRC_EXTRA gives its checksum; sent with its own sequence number",
                        msgid)
        self._crc_extras[msgid] = found
        return found

    def _send(self, data: bytes) -> None:
        peer = self.peer
        if peer is None:
            return  # nobody has spoken yet: like udpin, nothing goes out, and nothing is counted
        # Unwrapped from the first packet that went out, as the receiver unwraps from the first it
        # got: both counts are "last sequence + 1".
        for seq, _, _ in packet_headers(data):
            self._sent = seq + 1 if self._last_seq is None else self._sent + ((seq - self._last_seq) & 0xFF)
            self._last_seq = seq
        try:
            self.sock.sendto(data, peer)
        except OSError as exc:
            log.debug("MAVLink send to %s failed: %s", peer, exc)

    def listen(self, message_ids: Iterable[int], listener: Callable[[list[Decoded]], None],
               withhold_ids: Iterable[int] = ()) -> None:
        """Decode the messages ``message_ids`` of every datagram that arrives from now on (``FieldDecoder``
        from pymavlink's tables, pymavlink itself for the rest; on the receive thread, before the next
        datagram is read) and pass each datagram's to ``listener``.

        Why, beside MAVSDK (which still gets every datagram, less ``withhold_ids``): MAVSDK passes a
        subscribed message on only as JSON, through two more threads of its own, then the listener's;
        in lockstep each of those wake-ups happened for every message of every step, and the agents
        spent more CPU on that than on their decisions. Here a step's messages are in the listener's
        hands once :meth:`input_pending` says the socket is empty.

        ``withhold_ids``: messages MAVSDK is not given at all (telemetry only the listener reads: MAVSDK
        parses every message it gets and turns each into JSON for its MavlinkDirect plugin).
        """
        with self._rx_lock:
            self._listen_ids = frozenset(message_ids)
            self._withhold_ids = frozenset(withhold_ids)
            self._listener = listener

    def _for_mavsdk(self, data: bytes, framing: list) -> bytes:
        withhold = self._withhold_ids
        return b"".join(data[start:end] for start, end, _seq, _sysid, msgid in framing if msgid not in withhold)

    def _decode(self, data: bytes, framing: list) -> list[Decoded]:
        out: list[Decoded] = []
        for start, end, _seq, sysid, msgid in framing:
            if msgid not in self._listen_ids:
                continue
            fields = self._fields.fields(data, start, end, msgid)
            if fields is not None:
                out.append((fields["mavpackettype"], sysid, data[start + 6], msgid, fields))
                continue
            try:
                if end > len(data):
                    raise mavlink_common.MAVError(f"frame of {end - start} bytes cut at {len(data) - start}")
                msg = self._parser.decode(bytearray(data[start:end]))
            except mavlink_common.MAVError as exc:
                log.warning("MAVLink frame (message %d from system %d) dropped: %s", msgid, sysid, exc)
                out.append((None, sysid, 0, msgid, None))
                continue
            out.append((msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), msgid, msg.to_dict()))
        return out

    def input_pending(self) -> bool:
        """Whether a datagram is waiting in the socket or on its way into MAVSDK."""
        with self._rx_lock:
            waiting = array.array("i", [0])
            try:
                fcntl.ioctl(self.sock.fileno(), termios.FIONREAD, waiting, True)
            except OSError:
                return False
            return waiting[0] > 0

    def wait_input(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (wall clock) until ``done()``, looked at again after every datagram the receive thread
        hands on; False at the timeout."""
        with self._rx_done:
            return self._rx_done.wait_for(done, timeout_s)

    def _incoming(self) -> None:
        while not self._closed:
            try:
                readable, _, _ = select.select([self.sock], [], [], 0.2)
            except (OSError, ValueError):
                if self._closed:
                    return
                continue
            if not readable:
                continue
            with self._rx_lock:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    if self._closed:
                        return
                    continue
                self.peer = addr
                framing = list(frames(data))   # read once per datagram: counted, passed on, decoded
                self.received.update((sysid, m) for _, _, _, sysid, m in framing)
                for_mavsdk = self._for_mavsdk(data, framing) if self._withhold_ids else data
                if for_mavsdk:
                    self._mavsdk.pass_received_raw_bytes(for_mavsdk)
                listener = self._listener
                if listener is not None:
                    decoded = self._decode(data, framing)
                    if decoded:
                        listener(decoded)
            with self._rx_done:
                self._rx_done.notify_all()

    def close(self) -> None:
        self._closed = True
        try:
            self._mavsdk.unsubscribe_raw_bytes_to_be_sent(self._handle)
        except Exception:  # the MAVSDK instance may be gone already
            pass
        self._thread.join(timeout=1.0)
        self.sock.close()
