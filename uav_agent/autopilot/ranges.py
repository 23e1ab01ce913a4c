"""DISTANCE_SENSOR (132) and OBSTACLE_DISTANCE (330) fields -> body-frame :class:`RangeReading`s.

Pure functions over the messages' field dictionaries (as MAVSDK's MavlinkDirect or pymavlink's
``to_dict()`` give them), so that both autopilot flavours and the tests share one reading of the
MAVLink conventions:

- distances travel in centimetres; a reading at or beyond ``max_distance`` means nothing in range,
  and OBSTACLE_DISTANCE marks an unused slot with UINT16_MAX;
- a reading below ``min_distance`` means "closer than the sensor can measure": it is kept as the
  minimum distance, because for obstacle avoidance "too close to measure" is the worst case, not noise;
- DISTANCE_SENSOR's orientation is MAV_SENSOR_ROTATION (yaw steps of 45 degrees, 24 up, 25 down) or
  100 (custom) with the sensor's attitude in ``quaternion`` (w, x, y, z, body FRD);
- OBSTACLE_DISTANCE's angles are from the nose (frame BODY_FRD = 12) or from north (GLOBAL 0 /
  LOCAL_NED 1), in which case the vehicle's yaw turns them into body bearings.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from pymavlink.dialects.v20 import common as mavlink

from .types import RangeReading

UINT16_MAX = 65535
# MAV_SENSOR_ROTATION -> (bearing from the nose clockwise, elevation), degrees: NONE, YAW_45 .. YAW_315.
_SENSOR_ROTATION = {i: (45.0 * i, 0.0) for i in range(mavlink.MAV_SENSOR_ROTATION_YAW_315 + 1)}
_SENSOR_ROTATION[mavlink.MAV_SENSOR_ROTATION_PITCH_90] = (0.0, 90.0)    # looks up
_SENSOR_ROTATION[mavlink.MAV_SENSOR_ROTATION_PITCH_270] = (0.0, -90.0)  # looks down


def _direction_from_quaternion(q: Any) -> tuple[float, float] | None:
    """Bearing and elevation (degrees) of the body x axis rotated by q = (w, x, y, z); None if unset."""
    if q is None or len(q) != 4:
        return None
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-6 or not math.isfinite(norm):
        return None
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    vx = 1.0 - 2.0 * (y * y + z * z)
    vy = 2.0 * (x * y + w * z)
    vz = 2.0 * (x * z - w * y)  # FRD: positive is down
    return (math.degrees(math.atan2(vy, vx)) % 360.0,
            -math.degrees(math.asin(max(-1.0, min(1.0, vz)))))


def _distance_m(value_cm: float, min_cm: float, max_cm: float) -> float:
    if value_cm >= max_cm:
        return math.inf
    return max(value_cm, min_cm) / 100.0


def from_distance_sensor(fields: Mapping[str, Any], *, default_half_fov_deg: float) -> RangeReading | None:
    """One DISTANCE_SENSOR message; None when its orientation cannot be known."""
    orientation = int(fields.get("orientation", 0))
    if orientation == mavlink.MAV_SENSOR_ROTATION_CUSTOM:
        direction = _direction_from_quaternion(fields.get("quaternion"))
    else:
        direction = _SENSOR_ROTATION.get(orientation)
    if direction is None:
        return None
    hfov = float(fields.get("horizontal_fov", 0.0) or 0.0)
    half_fov = math.degrees(hfov) / 2.0 if hfov > 0.0 else default_half_fov_deg
    min_cm, max_cm = float(fields.get("min_distance", 0)), float(fields.get("max_distance", UINT16_MAX))
    return RangeReading(
        sensor_id=int(fields.get("id", 0)),
        bearing_deg=direction[0],
        elevation_deg=direction[1],
        half_fov_deg=half_fov,
        distance_m=_distance_m(float(fields.get("current_distance", UINT16_MAX)), min_cm, max_cm),
        time_boot_ms=int(fields.get("time_boot_ms", 0)),
        max_range_m=max_cm / 100.0,
    )


def _increment_deg(fields: Mapping[str, Any]) -> float:
    return float(fields.get("increment_f", 0.0) or 0.0) or float(fields.get("increment", 0) or 0)


def obstacle_slots(fields: Mapping[str, Any]) -> frozenset[int]:
    """The slots of one OBSTACLE_DISTANCE message that :func:`from_obstacle_distance` turns into
    readings (slot i is sensor ``sensor_id_base + i``); none when the message's geometry is unusable."""
    if _increment_deg(fields) <= 0.0:
        return frozenset()
    return frozenset(i for i, value in enumerate(fields.get("distances", ())) if int(value) != UINT16_MAX)


def from_obstacle_distance(fields: Mapping[str, Any], *, yaw_deg: float = 0.0,
                           sensor_id_base: int = 1000) -> list[RangeReading]:
    """Every used slot of one OBSTACLE_DISTANCE message, as horizontal readings.

    ``yaw_deg`` (the vehicle's NED heading) is needed only when the message is north-aligned.
    """
    increment = _increment_deg(fields)
    if increment <= 0.0:
        return []
    offset = float(fields.get("angle_offset", 0.0) or 0.0)
    frame = int(fields.get("frame", 0))
    to_body = 0.0 if frame == mavlink.MAV_FRAME_BODY_FRD else -yaw_deg
    min_cm, max_cm = float(fields.get("min_distance", 0)), float(fields.get("max_distance", UINT16_MAX))
    stamp_ms = int(fields.get("time_usec", 0)) // 1000
    half_fov, max_range_m = increment / 2.0, max_cm / 100.0
    # Positional, the loop's constants computed once: this runs for every bin of every message an agent
    # reads in flight (72 per LiDAR instant).
    readings = []
    for i, value in enumerate(fields.get("distances", ())):
        if int(value) == UINT16_MAX:
            continue
        readings.append(RangeReading(sensor_id_base + i, (offset + i * increment + to_body) % 360.0, 0.0, half_fov,
                                     _distance_m(float(value), min_cm, max_cm), stamp_ms, max_range_m))
    return readings
