"""Collective thrust + body torques -> per-rotor speed commands, with PX4-like saturation priority:
roll/pitch first, then collective, then yaw."""

from __future__ import annotations

import numpy as np

from . import kernels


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
        self.col_rp = np.ascontiguousarray(inv[:, 1:3], dtype=np.float64)   # (rotors, 2): roll, pitch
        self.col_y = np.ascontiguousarray(inv[:, 3], dtype=np.float64)
        self.tmax = rotor_max_thrust_n
        self.tmin = rotor_max_thrust_n * idle_command * idle_command
        self._out = np.zeros(self.n)

    def mix(self, thrust_n: float, tx: float, ty: float, tz: float) -> list[float]:
        kernels.mix(thrust_n, tx, ty, tz, self.col_t[0], self.col_rp, self.col_y, self.tmin, self.tmax, self._out)
        return self._out.tolist()
