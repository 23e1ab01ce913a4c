"""Angle wrapping, once for the whole stack. Both work on floats and on numpy arrays alike.

The half-open intervals are the ones every copy of these lines used before they met here; a change of
formula would move the last bit of some headings and with it the seeded missions' records."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_deg(angle):
    """Degrees into [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def wrap_rad(angle):
    """Radians into [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi
