"""The agent's link to its autopilot: one interface, one implementation per autopilot flavour.

    link = open_link("px4", "udpin://0.0.0.0:14540", system_id=1)
    await link.connect(); await link.wait_healthy(); await link.arm()
    await link.takeoff(20.0)
    await link.set_position_ned(10.0, 0.0, -20.0, yaw_deg=90.0)

See README.md in this folder for the contract and the template of a new flavour.
"""

from __future__ import annotations

from .ardupilot import ArduPilotLink
from .link import AutopilotLink
from .px4 import Px4Link
from .types import (AutopilotError, AutopilotTimeout, NoGimbal, ObstacleRanges, RangeReading, Telemetry,
                    VehicleDown)

FLAVOURS: dict[str, type[AutopilotLink]] = {"px4": Px4Link, "ardupilot": ArduPilotLink}

BASE_PORT = 14540


def default_url(robot_id: int) -> str:
    """PX4 SITL's convention: vehicle i sends its API link to UDP 14540 + i."""
    return f"udpin://0.0.0.0:{BASE_PORT + robot_id}"


def open_link(flavour: str, url: str, **kwargs) -> AutopilotLink:
    """The link for ``flavour`` (a key of :data:`FLAVOURS`) on a MAVSDK connection URL; not yet connected."""
    try:
        cls = FLAVOURS[flavour]
    except KeyError:
        raise ValueError(f"unknown autopilot flavour {flavour!r} (known: {', '.join(FLAVOURS)})") from None
    return cls(url, **kwargs)


__all__ = ["AutopilotError", "AutopilotLink", "AutopilotTimeout", "ArduPilotLink", "FLAVOURS", "NoGimbal",
           "ObstacleRanges", "Px4Link", "RangeReading", "VehicleDown", "Telemetry", "default_url", "open_link"]
