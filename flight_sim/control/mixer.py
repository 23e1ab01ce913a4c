"""Collective thrust + body torques -> per-rotor speed commands, with PX4-like saturation priority:
roll/pitch first, then collective, then yaw."""

from __future__ import annotations

import math

import numpy as np


class Mixer:
    def __init__(self, rotors: tuple[tuple[float, float, int], ...], torque_per_thrust_m: float,
                 rotor_max_thrust_n: float, idle_command: float):
        # Rows: total thrust, roll torque (-y T), pitch torque (x T), yaw torque (k spin T).
        a = np.array([[1.0] * len(rotors), [-r[1] for r in rotors], [r[0] for r in rotors],
                      [torque_per_thrust_m * r[2] for r in rotors]])
        inv = np.linalg.pinv(a)
        self.n = len(rotors)
        self.col_t = [float(v) for v in inv[:, 0]]
        self.col_rp = [(float(inv[i, 1]), float(inv[i, 2])) for i in range(self.n)]
        self.col_y = [float(v) for v in inv[:, 3]]
        self.tmax = rotor_max_thrust_n
        self.tmin = rotor_max_thrust_n * idle_command * idle_command

    def mix(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        n, tmin, tmax = self.n, self.tmin, self.tmax
        base = [thrust_n * c for c in self.col_t]
        rp = [tx * a + ty * b for a, b in self.col_rp]
        span = max(rp) - min(rp)
        room = tmax - tmin
        if span > room:
            k = room / span
            rp = [v * k for v in rp]
        # Shift the collective so roll/pitch fit between idle and full thrust.
        b0 = base[0]
        lo = tmin - min(rp)
        hi = tmax - max(rp)
        shift = max(lo, min(hi, b0)) - b0
        t = [base[i] + rp[i] + shift for i in range(n)]
        # Yaw gets what headroom is left.
        yw = [tz * c for c in self.col_y]
        s = 1.0
        for i in range(n):
            v = yw[i]
            if v > 0.0 and t[i] + v > tmax:
                s = min(s, max(0.0, (tmax - t[i]) / v))
            elif v < 0.0 and t[i] + v < tmin:
                s = min(s, max(0.0, (tmin - t[i]) / v))
        tm = self.tmax
        return [math.sqrt(max(0.0, min(tm, t[i] + s * yw[i])) / tm) for i in range(n)]
