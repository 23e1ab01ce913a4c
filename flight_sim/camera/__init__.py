"""The gimballed camera: ``Camera(world, ...)``, ``render(pose, t)``, ``render_window(pose, t0)``.

See README.md beside this file for the contract.
"""

from flight_sim.world.geometry import CameraPose

from .camera import Background, Camera, Degradation, Frame

__all__ = ["Background", "Camera", "CameraPose", "Degradation", "Frame"]
