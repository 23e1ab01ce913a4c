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
        if max(self.col_t) - min(self.col_t) > 1e-9:
            # The saturation handling shifts one collective for all rotors; a layout whose rotors
            # share thrust unequally would need a per-rotor shift.
            raise ValueError("rotor layout with an off-centre centre of thrust is not supported by this mixer")
        self.col_rp = [(float(inv[i, 1]), float(inv[i, 2])) for i in range(self.n)]
        self.col_y = [float(v) for v in inv[:, 3]]
        self.tmax = rotor_max_thrust_n
        self.tmin = rotor_max_thrust_n * idle_command * idle_command

    def mix(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        tmin, tmax = self.tmin, self.tmax
        rp = [tx * a + ty * b for a, b in self.col_rp]
        lo_rp, hi_rp = min(rp), max(rp)
        span = hi_rp - lo_rp
        room = tmax - tmin
        if span > room:
            k = room / span
            rp = [v * k for v in rp]
            lo_rp, hi_rp = lo_rp * k, hi_rp * k
        # Shift the collective so roll/pitch fit between idle and full thrust (col_t is uniform).
        base = thrust_n * self.col_t[0]
        base = max(tmin - lo_rp, min(tmax - hi_rp, base))
        # Yaw gets what headroom is left.
        s = 1.0
        out = []
        for r, c in zip(rp, self.col_y):
            t = base + r
            v = tz * c
            if v > 0.0:
                if t + v > tmax:
                    s = min(s, max(0.0, (tmax - t) / v))
            elif v < 0.0 and t + v < tmin:
                s = min(s, max(0.0, (tmin - t) / v))
            out.append((t, v))
        inv = 1.0 / tmax
        sq = math.sqrt
        res = []
        for t, v in out:
            f = (t + s * v) * inv
            res.append(sq(f) if 0.0 < f < 1.0 else (1.0 if f >= 1.0 else 0.0))
        return res
