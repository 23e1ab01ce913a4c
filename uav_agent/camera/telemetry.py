"""The vehicle's pose from its MAVLink telemetry, for stamping camera frames.

A plain UDP socket (``udpin:HOST:PORT``) parsed with pymavlink's MAVLink 2 ArduPilot dialect (a superset
of common: MOUNT_STATUS too), separate from the agent's MAVSDK link: the autopilot (or mavlink-router)
sends a second stream there. Only messages of the vehicle's system id are taken:

- GLOBAL_POSITION_INT (the autopilot, compid 1) -> world ENU metres through ``d3arc.geo`` from the
  scenario's world origin, the frame every other position of the stack is in. LOCAL_POSITION_NED is not
  used: its origin is the autopilot's EKF origin, not the world's;
- ATTITUDE (compid 1) -> body roll, pitch, yaw (NED heading) in degrees;
- GIMBAL_DEVICE_ATTITUDE_STATUS (any component) -> tilt below the horizon and pan from the nose (an
  earth-frame yaw is made relative with the vehicle's latest yaw), or ArduPilot's MOUNT_STATUS (pitch
  and yaw in centidegrees, the yaw taken as from the nose).

Each sample is stamped on this computer's monotonic clock when it arrived (a loopback or serial bridge
adds milliseconds, far under a frame period); a frame gets, of each kind, the sample nearest its capture.
"""

from __future__ import annotations

import collections
import logging
import math
import socket
import threading
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.angles import wrap_deg_exact
from d3arc.geo import GeoFrame

from .capture import nearest_index

log = logging.getLogger("uav_agent.camera")

HISTORY = 2048   # samples kept per kind: at 50 Hz, 40 s
AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1


class NoPose(RuntimeError):
    """No telemetry of some kind near a frame's capture time: the frame would carry no honest pose."""


@dataclass(frozen=True)
class Pose:
    position_m: tuple[float, float, float]
    attitude_deg: tuple[float, float, float]
    gimbal_deg: tuple[float, float]


def parse_udp(url: str) -> tuple[str, int]:
    """``udpin:HOST:PORT`` -> (host, port); ValueError otherwise."""
    scheme, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udpin" or not host or not port.isdigit():
        raise ValueError(f"--mavlink {url!r}: expected udpin:HOST:PORT (a serial telemetry port: bridge it "
                         "to UDP with mavlink-router)")
    return host, int(port)


def gimbal_angles(q, flags: int, vehicle_yaw_deg: float | None) -> tuple[float, float] | None:
    """(tilt below the horizon, pan from the nose) of a GIMBAL_DEVICE_ATTITUDE_STATUS quaternion (w, x, y, z),
    or None where the yaw is in the earth frame and the vehicle's yaw is not known yet."""
    w, x, y, z = (float(v) for v in q)
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x)))))
    yaw = math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
    # Earth frame: said by the flag, or (gimbal protocol before the frame flags) by YAW_LOCK alone.
    earth = bool(flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) or (
        not flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME and flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK)
    if earth:
        if vehicle_yaw_deg is None:
            return None
        yaw -= vehicle_yaw_deg
    return -pitch, wrap_deg_exact(yaw)


class _Track:
    """Stamped samples of one kind, oldest first."""

    def __init__(self):
        self.times: collections.deque[float] = collections.deque(maxlen=HISTORY)
        self.values: collections.deque = collections.deque(maxlen=HISTORY)

    def add(self, t: float, value) -> None:
        self.times.append(t)
        self.values.append(value)

    def nearest(self, t: float):
        j = nearest_index(self.times, t)
        return (None, math.inf) if j is None else (self.values[j], abs(self.times[j] - t))


class PoseListener(threading.Thread):
    """Listens on ``host:port`` for vehicle ``sysid``'s telemetry until ``stop()``; ``pose_at(t)``."""

    def __init__(self, host: str, port: int, sysid: int, geo: GeoFrame, clock=time.monotonic):
        super().__init__(name="camera-telemetry", daemon=True)
        self.sysid, self.geo, self.clock = sysid, geo, clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))       # OSError (port in use) goes to the caller, before any thread
        self.sock.settimeout(0.2)
        self.address = f"udpin:{host}:{self.sock.getsockname()[1]}"
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._lock = threading.Lock()
        self._tracks = {kind: _Track() for kind in ("position", "attitude", "gimbal")}
        self._yaw: float | None = None
        self._stop_event = threading.Event()
        self.received = 0

    def stop(self) -> None:
        self._stop_event.set()

    def run(self) -> None:
        try:
            while not self._stop_event.is_set():
                try:
                    data = self.sock.recv(65536)
                except socket.timeout:
                    continue
                t = self.clock()
                try:
                    msgs = self._parser.parse_buffer(data) or []
                except mavlink.MAVError:
                    continue   # robust parsing drops garbage; a bad CRC is not the vehicle's word
                for msg in msgs:
                    self.take(msg, t)
        finally:
            self.sock.close()

    def take(self, msg, t: float) -> None:
        """One decoded message received at ``t`` (public for tests that feed messages directly)."""
        if msg.get_srcSystem() != self.sysid:
            return
        name, compid = msg.get_type(), msg.get_srcComponent()
        with self._lock:
            self.received += 1
            if name == "GLOBAL_POSITION_INT" and compid == AUTOPILOT:
                self._tracks["position"].add(t, self.geo.to_local(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3))
            elif name == "ATTITUDE" and compid == AUTOPILOT:
                self._yaw = wrap_deg_exact(math.degrees(msg.yaw))
                self._tracks["attitude"].add(t, (math.degrees(msg.roll), math.degrees(msg.pitch), self._yaw))
            elif name == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                if len(msg.q) == 4 and all(math.isfinite(v) for v in msg.q):
                    angles = gimbal_angles(msg.q, msg.flags, self._yaw)
                    if angles is not None:
                        self._tracks["gimbal"].add(t, angles)
            elif name == "MOUNT_STATUS":
                self._tracks["gimbal"].add(t, (-msg.pointing_a / 100.0, wrap_deg_exact(msg.pointing_c / 100.0)))

    def pose_at(self, t: float, max_age_s: float) -> Pose:
        """The pose nearest ``t`` (monotonic), each kind within ``max_age_s`` of it; NoPose naming what is missing."""
        found, missing = {}, []
        with self._lock:
            for kind, track in self._tracks.items():
                value, age = track.nearest(t)
                if age > max_age_s:
                    missing.append(kind if value is None else f"{kind} ({age:.1f} s off)")
                found[kind] = value
        if missing:
            raise NoPose(f"no telemetry within {max_age_s:g} s of the capture for {', '.join(missing)} from "
                         f"system {self.sysid} on {self.address} ({self.received} of its messages heard)")
        return Pose(tuple(float(v) for v in found["position"]), tuple(float(v) for v in found["attitude"]),
                    tuple(float(v) for v in found["gimbal"]))
