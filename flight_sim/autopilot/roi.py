"""The region of interest, as PX4's navigator takes it (vehicle_roi) and its gimbal follows it: the
gimbal points at a location while one is set, however the vehicle flies, and goes back to neutral on
ROI_NONE. One function for the commands (COMMAND_LONG / COMMAND_INT) and the mission items alike.

- DO_SET_ROI_LOCATION (195): param1 the gimbal device (0, ours, or the manager), param5..7 the place.
- DO_SET_ROI_WPNEXT_OFFSET (196): at the navigator's current target, param5 pitch and param7 yaw
  offsets in degrees (param6, roll, has no axis here).
- DO_SET_ROI_NONE (197): release, gimbal to neutral.
- DO_SET_ROI (201, deprecated): param1 the MAV_ROI mode: NONE, WPNEXT, LOCATION (param5..7);
  WPINDEX and TARGET point at nothing PX4's gimbal knows: UNSUPPORTED.

The altitude is AMSL for a COMMAND_LONG (PX4's param7), by the frame for a COMMAND_INT or a mission
item (above home, above the terrain); NaN looks at the ground there. A latitude/longitude that is
NaN or out of range is DENIED.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import frames
from .commander import ACCEPTED, DENIED, UNSUPPORTED
from .gimbal_protocol import is_our_gimbal

LOCATION, WPNEXT_OFFSET = mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET
NONE, SET_ROI = mavlink.MAV_CMD_DO_SET_ROI_NONE, mavlink.MAV_CMD_DO_SET_ROI
ROI_NONE, ROI_WPNEXT, ROI_LOCATION = mavlink.MAV_ROI_NONE, mavlink.MAV_ROI_WPNEXT, mavlink.MAV_ROI_LOCATION


def _finite(*vals) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals)


def apply_roi(v, cmd: int, p: list, frame: int) -> int:
    """Set (or release) the vehicle's region of interest; the MAV_RESULT. ``p``: the seven parameters,
    lat/lon in degrees in p[4], p[5] (NaN where absent)."""
    g = v.gimbal
    if cmd == NONE:
        g.neutral()
        return ACCEPTED
    if cmd == LOCATION:
        if _finite(p[0]) and not is_our_gimbal(int(p[0])):
            return DENIED
        mode = ROI_LOCATION
    elif cmd == WPNEXT_OFFSET:
        mode = ROI_WPNEXT
    else:
        if not _finite(p[0]):
            return DENIED
        mode = int(p[0])
    if mode == ROI_NONE:
        g.neutral()
        return ACCEPTED
    if mode == ROI_WPNEXT:
        pitch = p[4] if cmd == WPNEXT_OFFSET and _finite(p[4]) else 0.0
        yaw = p[6] if cmd == WPNEXT_OFFSET and _finite(p[6]) else 0.0
        g.set_roi(None, next_waypoint=True, offsets=(pitch, yaw))
        return ACCEPTED
    if mode != ROI_LOCATION:
        return UNSUPPORTED
    lat, lon, alt = p[4], p[5], p[6]
    if not (_finite(lat, lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return DENIED
    if isinstance(alt, float) and math.isinf(alt):
        return DENIED
    x, y, _ = v.geo.to_local(lat, lon, 0.0)
    if not _finite(alt):
        z = v.terrain_at(x, y)
    elif frame in frames.RELATIVE_ALT:
        z = v.home[2] + alt
    elif frame in frames.TERRAIN_ALT:
        z = v.terrain_at(x, y) + alt
    else:
        z = alt - v.geo.alt0_m
    g.set_roi((x, y, z))
    return ACCEPTED


def item_params(it: dict) -> list:
    """A mission item's parameters as a command's: in a global frame x/y as degrees (NaN for 0, 0),
    else x/y as they are (MISSION_ITEM_INT carries param5/param6 there: WPNEXT_OFFSET's pitch)."""
    x, y = it["x"], it["y"]
    if it["frame"] in frames.GLOBAL:
        has_pos = not (x == 0 and y == 0)
        x, y = (x / 1e7, y / 1e7) if has_pos else (math.nan, math.nan)
    return [it["param1"], it["param2"], it["param3"], it["param4"], float(x), float(y), it["z"]]
