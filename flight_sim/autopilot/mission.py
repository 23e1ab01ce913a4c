"""Mission storage and the MAVLink mission micro-protocol state (upload/download), per mission type.

Items are kept as MISSION_ITEM_INT field dicts. Transfers time out and retry on the wall clock: they
guard the link, not the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MISSION, FENCE, RALLY = 0, 1, 2

# MAV_MISSION_RESULT
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID, INVALID_SEQUENCE, DENIED = 0, 1, 2, 3, 4, 5, 13, 14
OPERATION_CANCELLED = 15

MAX_ITEMS = 500
SUPPORTED_FRAMES = {0, 2, 3, 5, 6, 10, 11}   # global, mission (commands), relative alt, *_INT, terrain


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
        d["x"] = int(round(fx * 1e7)) if ok and d["frame"] in (0, 3, 10) else int(fx) if ok else 0
        d["y"] = int(round(fy * 1e7)) if ok and d["frame"] in (0, 3, 10) else int(fy) if ok else 0
    return d


def validate_item(d: dict) -> int:
    if d["frame"] not in SUPPORTED_FRAMES:
        return UNSUPPORTED_FRAME
    for k in ("param1", "param2", "param3", "param4"):
        if math.isinf(d[k]):
            return INVALID
    if not math.isfinite(d["z"]) and d["command"] in (16, 21, 22, 17, 19):
        return INVALID
    if d["frame"] in (0, 3, 5, 6, 10, 11) and d["command"] in (16, 17, 19, 21, 22):
        if not (-90e7 <= d["x"] <= 90e7 and -180e7 <= d["y"] <= 180e7):
            return INVALID
    return ACCEPTED
