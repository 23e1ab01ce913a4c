"""Mission storage and the state of a mission transfer (upload/download), per mission type; the
protocol that fills and serves them is mission_protocol.py.

Items are kept as MISSION_ITEM_INT field dicts. Transfers time out and retry on the wall clock: they
guard the link, not the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import frames

# MAV_MISSION_TYPE
MISSION, FENCE, RALLY = mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
TYPES = (MISSION, FENCE, RALLY)
ALL = mavlink.MAV_MISSION_TYPE_ALL

# MAV_MISSION_RESULT
ACCEPTED, ERROR = mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_ERROR
UNSUPPORTED_FRAME, UNSUPPORTED = mavlink.MAV_MISSION_UNSUPPORTED_FRAME, mavlink.MAV_MISSION_UNSUPPORTED
NO_SPACE, INVALID, DENIED = mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_INVALID, mavlink.MAV_MISSION_DENIED
INVALID_SEQUENCE, OPERATION_CANCELLED = mavlink.MAV_MISSION_INVALID_SEQUENCE, mavlink.MAV_MISSION_OPERATION_CANCELLED

# The navigation commands that fly to a position (and need an altitude, and lat/lon in a global frame).
POSITION_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TIME,
                     mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF)

MAX_ITEMS = 500
# The global frames, and MISSION for the commands that have no position.
SUPPORTED_FRAMES = frozenset(frames.GLOBAL + (mavlink.MAV_FRAME_MISSION,))


@dataclass
class Upload:
    mission_type: int
    count: int
    peer: tuple[int, int]
    items: list = field(default_factory=list)
    last_request_wall: float = 0.0
    retries: int = 0
    use_int: bool = True


class MissionStore:
    def __init__(self):
        self.lists: dict[int, list[dict]] = {MISSION: [], FENCE: [], RALLY: []}
        self.upload: Upload | None = None
        self.current = 0
        self.version = 0    # bumps on every change, so a running mission notices a new upload

    def items(self, mission_type: int) -> list[dict]:
        return self.lists.get(mission_type, [])

    def commit(self, mission_type: int, items: list[dict]) -> None:
        self.lists[mission_type] = items
        if mission_type == MISSION:
            self.current = 0
            self.version += 1

    def clear(self, mission_type: int) -> None:
        self.commit(mission_type, [])


def item_from_msg(m, use_int: bool) -> dict:
    """A MISSION_ITEM(_INT) message as a dict with integer-degree (1e7) x/y, as MISSION_ITEM_INT has them."""
    d = {k: getattr(m, k) for k in ("seq", "frame", "command", "current", "autocontinue",
                                    "param1", "param2", "param3", "param4", "z")}
    d["mission_type"] = getattr(m, "mission_type", 0)
    if use_int:
        d["x"], d["y"] = int(m.x), int(m.y)
    else:
        # Legacy float items carry degrees for global frames.
        fx, fy = float(m.x), float(m.y)
        ok = math.isfinite(fx) and math.isfinite(fy)
        d["x"] = int(round(fx * 1e7)) if ok and d["frame"] in frames.GLOBAL_FLOAT else int(fx) if ok else 0
        d["y"] = int(round(fy * 1e7)) if ok and d["frame"] in frames.GLOBAL_FLOAT else int(fy) if ok else 0
    return d


def validate_item(d: dict) -> int:
    if d["frame"] not in SUPPORTED_FRAMES:
        return UNSUPPORTED_FRAME
    for k in ("param1", "param2", "param3", "param4"):
        if math.isinf(d[k]):
            return INVALID
    if not math.isfinite(d["z"]) and d["command"] in POSITION_COMMANDS:
        return INVALID
    if d["frame"] in frames.GLOBAL and d["command"] in POSITION_COMMANDS:
        if not (-90e7 <= d["x"] <= 90e7 and -180e7 <= d["y"] <= 180e7):
            return INVALID
    return ACCEPTED
