"""The vehicle's MAVLink endpoint, as PX4's mavlink module is one instance per link set: the links and
their parsers, the dispatch of each incoming message to the protocol that handles it, the stream tables
(one per link) and their schedule, and the .tlog of everything on the wire. The link's own small
messages are here too: a GCS's HEARTBEAT, PING, TIMESYNC, MAVFTP (NAKed), REQUEST_DATA_STREAM.

The protocols are their own modules: commands.py (COMMAND_LONG/INT, SET_MODE), mission_protocol.py,
param_protocol.py, offboard.py (setpoints and sticks), gimbal_protocol.py (gimbal v2's set messages),
streams.py (what each telemetry message says).

Every MAVLink time field comes from the simulation clock (``vehicle.t``); stream rates are per
simulated second. Link-side timeouts (mission transfer retries) run on the wall clock.
"""

from __future__ import annotations

import contextlib
import logging
import struct
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config.keys import signing_keys

from . import flavour as F
from .commander import WARNING
from .commands import Commands
from .gimbal_protocol import GimbalProtocol
from .links import Tlog, UdpLink
from .log_protocol import LogProtocol
from .mission_protocol import MissionProtocol
from .offboard import Offboard
from .packing import FastPacking
from .param_protocol import ParamProtocol
from .signing import advance_clock, sign_and_check
from .streams import ARDUPILOT_RATES, DATA_STREAM_GROUPS, MAX_STREAM_HZ, PX4_RATES, Telemetry

log = logging.getLogger("flight_sim")

AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1

# MAVFTP (FILE_TRANSFER_PROTOCOL's payload): the byte offsets of its header, and what a NAK says.
_FTP_SEQ, _FTP_SESSION, _FTP_OPCODE, _FTP_SIZE, _FTP_REQ_OPCODE, _FTP_DATA = 0, 2, 3, 4, 5, 12
_FTP_HEADER = 12
_FTP_PAYLOAD = 251
# Opening, creating, writing, removing or renaming a file, creating a directory: there is no such
# file (FileNotFound); anything else is a command this server does not have (UnknownCommand).
_FTP_NO_FILE = (mavlink.MAV_FTP_OPCODE_OPENFILERO, mavlink.MAV_FTP_OPCODE_CREATEFILE, mavlink.MAV_FTP_OPCODE_WRITEFILE,
                mavlink.MAV_FTP_OPCODE_REMOVEFILE, mavlink.MAV_FTP_OPCODE_CREATEDIRECTORY,
                mavlink.MAV_FTP_OPCODE_RENAME)


class _Wire:
    """File-like sink for pymavlink: each packed packet goes to every link and to the tlog."""

    def __init__(self, ep: "MavlinkEndpoint"):
        self.ep = ep

    def write(self, buf: bytes) -> None:
        self.ep._write(buf)


class MavlinkEndpoint:
    def __init__(self, vehicle, links: list[UdpLink], tlog: Tlog | None = None, epoch_unix: float | None = None,
                 uid_salt: int = 0, signing_key: bytes | None = None):
        self.v = vehicle
        vehicle.endpoint = self
        self.links = links
        self.tlog = tlog
        self.epoch_unix = time.time() if epoch_unix is None else epoch_unix
        self.sysid = vehicle.sysid
        # pymavlink's, with the streams' messages packed from its tables (packing.py: the same bytes).
        self.mav = FastPacking(mavlink.MAVLink(_Wire(self), srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPID))
        self.parsers = []
        for _ in links:
            p = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=AUTOPILOT_COMPID)
            p.robust_parsing = True
            self.parsers.append(p)
        # MAVLink 2 signing (signing.py), with the key the scenario's key file gives this vehicle; no
        # key file, the default, leaves every byte on the wire as it was.
        if signing_key is None:
            keys = signing_keys(vehicle.config)
            signing_key = keys.for_sysid(self.sysid) if keys is not None else None
        self.signing = signing_key is not None
        if self.signing:
            sign_and_check(self.mav, signing_key, sign_outgoing=True)
            for p in self.parsers:
                sign_and_check(p, signing_key, sign_outgoing=False)
            log.info("vehicle %d: MAVLink 2 signing on; unsigned messages refused", self.sysid)
        self.uid = ((0xD3A2C << 20) ^ (uid_salt & 0xFFFFF)) << 8 | (self.sysid & 0xFF)
        # AUTOPILOT_VERSION's 18-byte hardware uid: the 64-bit uid (per vehicle and run) and the sysid.
        self.uid2 = self.uid.to_bytes(8, "big") + b"D3ARC-SIM" + bytes([self.sysid & 0xFF])
        self.git_hash = F.firmware_git_hash()
        base = PX4_RATES if vehicle.flavour.name == "px4" else ARDUPILOT_RATES
        self.default_rates = dict(base)
        # One stream table per link, as PX4 keeps one per MAVLink instance: SET_MESSAGE_INTERVAL and
        # REQUEST_DATA_STREAM change the streams of the link they came in on, so a companion computer
        # can stop what it does not use without a ground station losing it.
        # (one table also without links: the streams then still go to the tlog)
        self.link_streams: list[dict[int, list]] = [{} for _ in range(max(1, len(links)))]
        self.rx_link: int | None = None       # the link whose input is being handled
        # The links the stream message being packed goes to (None: all). Per thread: the keepalive
        # thread's heartbeat, sent meanwhile, goes to every link.
        self._sending = threading.local()
        self._lidar_hz = vehicle.config.sensing.lidar_rate_hz
        for mid in base:
            self.set_rate(mid, self.default_hz(mid))
        # The protocols, each with the messages it handles.
        self.telemetry = Telemetry(self)
        self.param_protocol = ParamProtocol(self)
        self.mission_protocol = MissionProtocol(self)
        self.commands = Commands(self)
        self.offboard = Offboard(self)
        self.gimbal_protocol = GimbalProtocol(self)
        self.log_protocol = LogProtocol(self)
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat, "PING": self._on_ping, "TIMESYNC": self._on_timesync,
            "REQUEST_DATA_STREAM": self._on_request_data_stream, "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        for protocol in (self.commands, self.offboard, self.param_protocol, self.mission_protocol,
                         self.gimbal_protocol, self.log_protocol, vehicle.follow):
            self._handlers.update(protocol.handlers())
        self.rx_messages = 0
        self.rx_errors = 0
        self.tx_errors = 0
        self._last_reject_text = 0.0
        self._wlock = threading.Lock()
        self._holding = False
        self.applied_seq = 0     # packets applied from the companion, as the sender counts them
        self._seq_unwrapped: dict[tuple[int, int], int] = {}
        self.gcs_heartbeat_wall = 0.0
        self._last_flush = time.monotonic()

    # -- plumbing --------------------------------------------------------------------------------
    def _write(self, buf: bytes) -> None:
        # The keepalive thread may send a heartbeat while the step loop sends: keep each packet's
        # tlog stamp and bytes together, and its place in the queue.
        if self.v.failures.mavlink_off:
            return      # an injected MAVLink signal loss (failures.py): silent on every link
        with self._wlock:
            targets = getattr(self._sending, "targets", None)
            links = self.links if targets is None else [self.links[i] for i in targets]
            if self._holding:
                for link in links:
                    link.queue(buf)
            else:
                for link in links:
                    link.send(buf)
            if self.tlog is not None:
                self.tlog.write(self.unix_usec(), buf)

    def hold(self) -> None:
        """Queue outgoing packets until ``flush``, which sends them in order, several to a datagram."""
        self._holding = True

    def flush(self) -> None:
        with self._wlock:
            self._holding = False
            for link in self.links:
                link.flush()

    @contextlib.contextmanager
    def on_link(self, link: int | None):
        """Send what is packed inside the block on ``link`` only (None: every link): a reply to the
        link its request came in on, as PX4 answers on the MAVLink instance that asked."""
        self._sending.targets = None if link is None else [link]
        try:
            yield
        finally:
            self._sending.targets = None

    def unix_usec(self) -> int:
        return int((self.epoch_unix + self.v.t) * 1e6)

    def boot_ms(self) -> int:
        return int(self.v.t * 1000.0) & 0xFFFFFFFF

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self.tlog is not None:
            self.tlog.close()

    # -- stream tables ---------------------------------------------------------------------------
    @property
    def streams(self) -> dict[int, list]:
        """The API link's streams: message id -> [interval s, next due s]."""
        return self.link_streams[0]

    def set_rate(self, mid: int, hz: float, link: int | None = None) -> None:
        """Stream ``mid`` at ``hz`` (0: off) on ``link`` (None: every link)."""
        for i, table in enumerate(self.link_streams):
            if link is not None and i != link:
                continue
            if hz > 0:
                # Slower than one message in 1000 s is as good as off, and keeps intervals in int32 µs.
                table[mid] = [1.0 / max(hz, 1e-3), self.v.t]
            else:
                table.pop(mid, None)

    def default_hz(self, mid: int) -> float:
        """The flavour's rate for ``mid`` (the LiDAR's for the distance sensors; 0: not streamed)."""
        hz = self.default_rates.get(mid, 0.0)
        return self._lidar_hz if hz < 0 else hz

    # -- per slow tick ---------------------------------------------------------------------------
    def poll(self, t: float) -> None:
        for index, (link, parser) in enumerate(zip(self.links, self.parsers)):
            self.rx_link = index
            datagrams = link.recv()
            if self.signing and datagrams:
                advance_clock(parser)
            for data in datagrams:
                try:
                    msgs = parser.parse_buffer(data)
                except Exception:   # pymavlink raises on some malformed frames even in robust mode
                    self.rx_errors += 1
                    msgs = None
                # A UDP datagram holds whole packets: whatever a bad one left half-parsed must not
                # make the parser wait for (and swallow) the next datagram's bytes.
                if parser.buf_index < len(parser.buf) or msgs is None:
                    parser.buf = bytearray()
                    parser.buf_index = 0
                    parser.expected_length = mavlink.HEADER_LEN_V1 + 2
                    parser.have_prefix_error = False
                for m in msgs or ():
                    self._handle(m)
                    if link is self.links[0]:
                        self._count_applied(m)
        self.rx_link = None
        if self.signing:
            advance_clock(self.mav)
        self.mission_protocol.check_upload_timeout()
        self.param_protocol.send_queued()
        self.log_protocol.send_queued()

    def _count_applied(self, m) -> None:
        """Unwrap the 8-bit MAVLink sequence of each companion source on the API link, so a lockstep
        gate can ask "has the packet the agent sent as its k-th been applied?" (k = the sender's
        ``total_packets_sent`` with pymavlink; senders start at seq 0). Lost packets do not stall it."""
        if m.get_type() == "BAD_DATA":
            return
        key = (m.get_srcSystem(), m.get_srcComponent())
        if key == (self.sysid, AUTOPILOT_COMPID):
            return
        seq = m.get_seq()
        last = self._seq_unwrapped.get(key)
        n = seq if last is None else last + ((seq - last) & 0xFF)
        self._seq_unwrapped[key] = n
        if n + 1 > self.applied_seq:
            self.applied_seq = n + 1

    def stream(self, t: float) -> None:
        # Each due message is packed once and goes to the links it is due on.
        due: dict[int, list[int]] = {}
        for i, table in enumerate(self.link_streams):
            for mid, st in table.items():
                if t + 1e-9 >= st[1]:
                    interval = st[0]
                    st[1] = st[1] + interval if t - st[1] < interval else t + interval
                    due.setdefault(mid, []).append(i)
        every_table = len(self.link_streams)
        senders = self.telemetry.senders
        for mid, targets in due.items():
            fn = senders.get(mid)
            if fn is None:
                continue
            self._sending.targets = None if len(targets) == every_table else targets
            try:
                fn()
            except (struct.error, OverflowError, ValueError, TypeError) as e:
                # A value that does not fit its field must cost one message, not the simulator.
                self.tx_errors += 1
                if self.tx_errors < 5:
                    log.warning("vehicle %d: could not send message %d: %s", self.sysid, mid, e)
            finally:
                self._sending.targets = None
        w = time.monotonic()
        if w - self._last_flush > 1.0:
            self._last_flush = w
            if self.tlog is not None:
                self.tlog.flush()
            for link in self.links:
                link.expire_peers()

    # -- dispatch --------------------------------------------------------------------------------
    def _handle(self, m) -> None:
        name = m.get_type()
        if name == "BAD_DATA":
            self.rx_errors += 1
            return
        self.rx_messages += 1
        if self.tlog is not None:
            try:
                self.tlog.write(self.unix_usec(), m.get_msgbuf())
            except Exception:
                pass
        h = self._handlers.get(name)
        if h is None:
            return
        ts = getattr(m, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            return
        tc = getattr(m, "target_component", None)
        if tc is not None and tc not in (0, AUTOPILOT_COMPID) and name not in ("HEARTBEAT",):
            return
        try:
            h(m)
        except Exception as e:   # a message we cannot act on must never stop the simulator
            self.rx_errors += 1
            w = time.monotonic()
            if w - self._last_reject_text >= 1.0:     # one line a second, however hard it is fuzzed
                self._last_reject_text = w
                self.v.statustext(WARNING, f"Ignored {name}: {type(e).__name__}")

    # -- the link's own messages -----------------------------------------------------------------
    def _on_heartbeat(self, m) -> None:
        if m.type == mavlink.MAV_TYPE_GCS:
            self.gcs_heartbeat_wall = time.monotonic()

    def _on_ping(self, m) -> None:
        if m.target_system == 0 and m.target_component == 0:
            self.mav.ping_send(time_usec=m.time_usec, seq=m.seq, target_system=m.get_srcSystem(),
                               target_component=m.get_srcComponent())

    def _on_timesync(self, m) -> None:
        if m.tc1 == 0:
            self.mav.timesync_send(tc1=int(self.v.t * 1e9), ts1=m.ts1)

    def _on_ftp(self, m) -> None:
        """The simulator has no file system to serve: NAK every MAVFTP request at once, so clients
        (MAVProxy's parameter fetch, QGroundControl's metadata) fall back to the plain protocols
        instead of waiting out their FTP timeouts."""
        req = bytes(m.payload)
        if len(req) < _FTP_HEADER:
            return
        opcode = req[_FTP_OPCODE]
        if opcode in (mavlink.MAV_FTP_OPCODE_ACK, mavlink.MAV_FTP_OPCODE_NAK):   # a reply sent to us
            return
        err = mavlink.MAV_FTP_ERR_FILENOTFOUND if opcode in _FTP_NO_FILE else mavlink.MAV_FTP_ERR_UNKNOWNCOMMAND
        out = bytearray(_FTP_PAYLOAD)
        seq = (int.from_bytes(req[_FTP_SEQ:_FTP_SEQ + 2], "little") + 1) & 0xFFFF   # a reply: the request's seq + 1
        out[_FTP_SEQ:_FTP_SEQ + 2] = seq.to_bytes(2, "little")
        out[_FTP_SESSION] = req[_FTP_SESSION]
        out[_FTP_OPCODE] = mavlink.MAV_FTP_OPCODE_NAK
        out[_FTP_SIZE] = 1                      # the data: the error code
        out[_FTP_REQ_OPCODE] = opcode
        out[_FTP_DATA] = err
        self.mav.file_transfer_protocol_send(target_network=0, target_system=m.get_srcSystem(),
                                             target_component=m.get_srcComponent(), payload=list(out))

    def _on_request_data_stream(self, m) -> None:
        hz = float(m.req_message_rate) if m.start_stop else 0.0
        groups = DATA_STREAM_GROUPS.keys() if m.req_stream_id == mavlink.MAV_DATA_STREAM_ALL else [m.req_stream_id]
        for g in groups:
            for mid in DATA_STREAM_GROUPS.get(g, ()):
                if mid not in self.v.flavour.never_sends:   # ArduPilot's groups hold only what it sends
                    self.set_rate(mid, min(MAX_STREAM_HZ, hz), self.rx_link)

    # -- outgoing messages -----------------------------------------------------------------------
    def keepalive(self, quiet_s: float = 1.0) -> None:
        """A HEARTBEAT if none went out for ``quiet_s`` wall seconds: clients watch the link on the wall
        clock (MAVSDK drops a system after 3 s), so while simulated time is held (a lockstep master
        waiting for a participant) the link must still look alive. It moves nothing, and says nothing
        new: it repeats the last heartbeat the stream sent (the present state only before the first).
        Sent at a moment of the wall clock, a heartbeat with news (a mode taken, arming) would let an
        agent waiting for that news see it on a step that depends on this machine's speed (seen: a
        take-off that ended 0.1 s early in one run of three)."""
        if time.monotonic() - self.telemetry.last_heartbeat_wall >= quiet_s:
            self.telemetry.send_heartbeat(repeat=True)

    # What the vehicle sends on its own events (vehicle.py), and a heartbeat now; streams.py packs them.
    def send_heartbeat(self, repeat: bool = False) -> None:
        self.telemetry.send_heartbeat(repeat)

    def send_statustext(self, severity: int, text: str) -> None:
        self.telemetry.send_statustext(severity, text)

    def send_home(self) -> None:
        self.telemetry.send_home()

    def send_mission_current(self) -> None:
        self.telemetry.send_mission_current()

    def send_mission_reached(self, seq: int) -> None:
        self.telemetry.send_mission_reached(seq)
