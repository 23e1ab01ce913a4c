"""The autopilot: commander (arming, modes, failsafes), navigator (takeoff, land, RTL, mission), gimbal
manager, parameters and the MAVLink endpoint with its protocols (commands, missions, parameters,
offboard setpoints, gimbal v2, telemetry streams), in a PX4 or an ArduPilot flavour. See flight_sim/README.md."""

from .flavour import ARDUPILOT, FLAVOURS, PX4, Flavour
from .vehicle import Vehicle, VehicleConfig

__all__ = ["ARDUPILOT", "FLAVOURS", "Flavour", "PX4", "Vehicle", "VehicleConfig"]
