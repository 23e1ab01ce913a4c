"""Flavours: how the same vehicle names its modes, encodes parameters and takes off on the wire.

Internal modes are strings; a flavour maps them to HEARTBEAT (base_mode, custom_mode) and back.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import params as P

# Internal modes. HOLD-like manual modes exist so a client can select them; without an RC they hold.
HOLD, TAKEOFF, LAND, RTL, OFFBOARD, MISSION, GUIDED = "HOLD", "TAKEOFF", "LAND", "RTL", "OFFBOARD", "MISSION", "GUIDED"
ORBIT = "ORBIT"     # PX4's orbit (MAV_CMD_DO_ORBIT): main mode POSCTL, sub mode ORBIT
FOLLOW = "FOLLOW_TARGET"    # PX4's follow-me (FOLLOW_TARGET messages): main mode AUTO, sub mode FOLLOW_TARGET
MANUAL_LIKE = ("MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "STABILIZE", "ALT_HOLD", "POSHOLD", "BRAKE")

class CAP:
    """pymavlink's MAV_PROTOCOL_CAPABILITY bits by their short names (AUTOPILOT_VERSION.capabilities)."""


for _name in dir(mavlink):
    if _name.startswith("MAV_PROTOCOL_CAPABILITY_"):
        setattr(CAP, _name[len("MAV_PROTOCOL_CAPABILITY_"):], getattr(mavlink, _name))


@functools.lru_cache(maxsize=1)
def firmware_git_hash() -> bytes:
    """AUTOPILOT_VERSION.flight_custom_version: the first 8 bytes of the simulator's git commit, in the
    order PX4 sends its own (its 64-bit binary hash, little-endian); zeros outside a git checkout."""
    root = Path(__file__).resolve().parents[2] / ".git"
    try:
        head = (root / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            ref = head[5:]
            path = root / ref
            if path.exists():
                head = path.read_text().strip()
            else:
                packed = (root / "packed-refs").read_text().splitlines()
                head = next(line.split()[0] for line in packed if line.endswith(" " + ref))
        return bytes.fromhex(head[:16])[::-1]
    except (OSError, ValueError, StopIteration):
        return bytes(8)


# MAV_MODE_FLAG: HEARTBEAT's base_mode bits
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MANUAL_INPUT = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
STABILIZE_ENABLED = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
GUIDED_ENABLED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
AUTO_ENABLED = mavlink.MAV_MODE_FLAG_AUTO_ENABLED
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class Flavour:
    name: str
    autopilot: int                      # MAV_AUTOPILOT
    modes: dict[str, int]               # internal -> custom_mode
    auto_modes: frozenset[str]
    param_defs: Callable
    encode_param: Callable[[int, float], float]
    decode_param: Callable[[int, float], float]
    capabilities: int
    flight_sw_version: int
    # MISSION_ITEM_REACHED for every item done, DO commands and delays included (PX4's navigator reports
    # each item it completes; ArduPilot only the NAV commands it verifies). MAVSDK's mission plugin
    # counts on PX4's: it puts a DO_CHANGE_SPEED after every waypoint with a speed, and calls the
    # mission finished once the last item is reached.
    reports_every_item_reached: bool = False
    # Message ids the autopilot never sends (it only receives them, or has no such message):
    # SET_MESSAGE_INTERVAL and REQUEST_MESSAGE fail for them.
    never_sends: frozenset[int] = frozenset()

    def custom_mode(self, mode: str) -> int:
        return self.modes.get(mode, self.modes[HOLD])

    def base_mode(self, mode: str, armed: bool) -> int:
        b = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED
        if mode in self.auto_modes:
            b |= GUIDED_ENABLED | AUTO_ENABLED
        elif mode in (OFFBOARD, GUIDED, "POSCTL", "LOITER"):
            b |= GUIDED_ENABLED
        else:
            b |= MANUAL_INPUT
        return b | (SAFETY_ARMED if armed else 0)

    def mode_from_custom(self, custom: int) -> str | None:
        for name, code in self.modes.items():
            if code == custom:
                return name
        if self.name == "px4":
            # PX4 accepts a main mode without a sub mode for AUTO: main AUTO alone means LOITER.
            main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
            if main == 4 and sub == 0:
                return HOLD
        return None


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


PX4 = Flavour(
    name="px4", autopilot=mavlink.MAV_AUTOPILOT_PX4,
    modes={"MANUAL": _px4(1), "ALTCTL": _px4(2), "POSCTL": _px4(3), HOLD: _px4(4, 3), TAKEOFF: _px4(4, 2),
           MISSION: _px4(4, 4), RTL: _px4(4, 5), LAND: _px4(4, 6), OFFBOARD: _px4(6), "STABILIZED": _px4(7),
           ORBIT: _px4(3, 1), FOLLOW: _px4(4, 8)},
    auto_modes=frozenset({HOLD, TAKEOFF, MISSION, RTL, LAND, ORBIT, FOLLOW}),
    param_defs=P.px4_params, encode_param=P.encode_px4, decode_param=P.decode_px4,
    # pymavlink's MAV_PROTOCOL_CAPABILITY bits, as PX4 sets them less FTP (MAVFTP is NAKed here).
    capabilities=(CAP.MISSION_FLOAT | CAP.PARAM_FLOAT | CAP.MISSION_INT | CAP.COMMAND_INT | CAP.PARAM_ENCODE_BYTEWISE
                  | CAP.SET_ATTITUDE_TARGET | CAP.SET_POSITION_TARGET_LOCAL_NED | CAP.SET_POSITION_TARGET_GLOBAL_INT
                  | CAP.FLIGHT_TERMINATION | CAP.MAVLINK2 | CAP.MISSION_FENCE | CAP.MISSION_RALLY
                  | CAP.COMPONENT_IMPLEMENTS_GIMBAL_MANAGER),
    flight_sw_version=(1 << 24) | (14 << 16) | (0 << 8) | 255,   # v1.14.0 release
    reports_every_item_reached=True,
)

ARDUPILOT = Flavour(
    name="ardupilot", autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={"STABILIZE": 0, "ALT_HOLD": 2, MISSION: 3, GUIDED: 4, HOLD: 5, RTL: 6, LAND: 9, "POSHOLD": 16,
           "BRAKE": 17},
    auto_modes=frozenset({MISSION, RTL, LAND}),
    param_defs=P.ardupilot_params, encode_param=P.encode_cast, decode_param=P.decode_cast,
    # As ArduCopter sets them, less FTP and TERRAIN (neither is served here).
    capabilities=(CAP.MISSION_FLOAT | CAP.PARAM_FLOAT | CAP.MISSION_INT | CAP.COMMAND_INT | CAP.PARAM_ENCODE_C_CAST
                  | CAP.SET_POSITION_TARGET_LOCAL_NED | CAP.SET_POSITION_TARGET_GLOBAL_INT | CAP.SET_ATTITUDE_TARGET
                  | CAP.FLIGHT_TERMINATION | CAP.MAVLINK2 | CAP.MISSION_FENCE | CAP.MISSION_RALLY),
    flight_sw_version=(4 << 24) | (5 << 16) | (7 << 8) | 255,
    # OBSTACLE_DISTANCE and ODOMETRY are what ArduPilot takes in from a companion (proximity, visual
    # odometry); ORBIT_EXECUTION_STATUS is PX4's. Its proximity sectors go out as DISTANCE_SENSOR.
    never_sends=frozenset((mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE, mavlink.MAVLINK_MSG_ID_ODOMETRY,
                           mavlink.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS)),
)

FLAVOURS = {"px4": PX4, "ardupilot": ARDUPILOT}
