"""Physics of one multirotor: a JSBSim rigid body driven by a rotor/motor model, with a battery.

Contract (SI units): ``QuadBody(params, x, y, yaw_deg, terrain, dt)`` places a vehicle on the terrain
at world ENU (x, y); ``step(motor_commands)`` advances one frame of ``dt`` seconds, where the commands
are normalised rotor speeds 0..1 in PX4 quad-X order; ``state`` is a :class:`BodyState`.
"""

from .model import GRAVITY, Battery, Motors, QuadParams
from .quad import AIRCRAFT_NAME, AIRCRAFT_ROOT, BodyState, QuadBody

__all__ = ["AIRCRAFT_NAME", "AIRCRAFT_ROOT", "Battery", "BodyState", "GRAVITY", "Motors", "QuadBody", "QuadParams"]
