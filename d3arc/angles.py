"""Angle wrapping, once for the whole stack.

``wrap_deg`` and ``wrap_rad`` work on floats and numpy arrays alike; ``wrap_deg_exact`` on floats. The
formulas are the ones each copy of these lines used before they met here: ``wrap_deg``'s ``+ 180``
rounds the last bit of about half of all angles, where ``fmod`` is exact, so moving a user from one to
the other moves the seeded missions' records."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_deg(angle):
    """Degrees into [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def wrap_rad(angle):
    """Radians into [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def wrap_deg_exact(angle: float) -> float:
    """Degrees into (-180, 180], without rounding (the agent's reading of its vehicle's heading)."""
    y = math.fmod(angle, 360.0)
    if y <= -180.0:
        y += 360.0
    elif y > 180.0:
        y -= 360.0
    return y
