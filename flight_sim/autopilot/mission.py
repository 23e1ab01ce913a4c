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


# An uploaded fence's items (MAV_CMD_NAV_FENCE_*): polygons as runs of vertices (param1 = their count),
# circles with their radius in param1.
POLY_IN = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN, CIRCLE_OUT = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def fence_shapes(items: list[dict], geo) -> tuple[list, list]:
    """(inclusions, exclusions) of a fence list in world ENU metres: ("circle", (x, y), r) or
    ("polygon", [(x, y), ...]). Polygons with fewer than 3 vertices and items of other kinds are skipped."""
    inc, exc = [], []
    i = 0
    while i < len(items):
        it = items[i]
        cmd = it["command"]
        x, y, _ = geo.to_local(it["x"] / 1e7, it["y"] / 1e7, 0.0)
        if cmd in (CIRCLE_IN, CIRCLE_OUT):
            if math.isfinite(it["param1"]) and it["param1"] > 0:
                (inc if cmd == CIRCLE_IN else exc).append(("circle", (x, y), float(it["param1"])))
            i += 1
        elif cmd in (POLY_IN, POLY_OUT):
            n = int(it["param1"]) if math.isfinite(it["param1"]) else 0
            run = items[i:i + max(n, 1)]
            if n >= 3 and len(run) == n and all(r["command"] == cmd for r in run):
                pts = [geo.to_local(r["x"] / 1e7, r["y"] / 1e7, 0.0)[:2] for r in run]
                (inc if cmd == POLY_IN else exc).append(("polygon", pts))
            i += max(n, 1)
        else:
            i += 1
    return inc, exc


def shape_contains(shape, x: float, y: float) -> bool:
    if shape[0] == "circle":
        (cx, cy), r = shape[1], shape[2]
        return math.hypot(x - cx, y - cy) <= r
    pts, inside = shape[1], False
    for (x1, y1), (x2, y2) in zip(pts, pts[1:] + pts[:1]):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
