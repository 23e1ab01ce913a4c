"""The world: terrain, forest, fire sites and base stations, the fire, and ground-truth queries.

See README.md beside this file for the contract; ``World.from_config(config)`` is the entry point.
"""

from .fire import Fire, Particles
from .forest import Forest, Tree
from .geometry import CameraPose, camera_basis, pixel_rays, project
from .terrain import Terrain
from .world import Bounds, FireView, World

__all__ = ["Bounds", "CameraPose", "Fire", "FireView", "Forest", "Particles", "Terrain", "Tree", "World",
           "camera_basis", "pixel_rays", "project"]
