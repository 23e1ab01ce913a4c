"""Physical parameters of the Iris-class quadrotor and its rotor/motor/battery models (SI units).

The JSBSim file carries mass, inertia, gear and drag; this module carries what JSBSim does not model
for an externally forced body: rotor thrust and torque from a motor command, the motors' first-order
lag, and the battery that feeds them. Numbers are Iris-like (PX4 Gazebo iris) scaled to the paper's
1.816 kg and 100 mm rotors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

GRAVITY = 9.80665
AIR_DENSITY = 1.225
N_TO_LBF = 1.0 / 4.4482216152605
NM_TO_LBFFT = 1.0 / 1.3558179483314

# PX4 quad-X order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
# (forward m, right m, spin) where spin +1 = CCW seen from above, whose reaction torque yaws the body
# clockwise (+yaw in FRD).
ROTORS_QUAD_X: tuple[tuple[float, float, int], ...] = (
    (0.13, 0.22, +1), (-0.13, -0.20, +1), (0.13, -0.22, -1), (-0.13, 0.20, -1))


@dataclass(frozen=True)
class QuadParams:
    mass_kg: float = 1.816
    rotor_radius_m: float = 0.10
    inertia: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)
    rotors: tuple[tuple[float, float, int], ...] = ROTORS_QUAD_X
    # Thrust T = CT rho n^2 D^4 with CT 0.11 and 200 rev/s at full command: 8.6 N per rotor, a
    # thrust-to-weight of 1.9 as on an Iris.
    thrust_coeff: float = 0.11
    max_rev_per_s: float = 200.0
    torque_per_thrust_m: float = 0.016   # rotor drag torque / thrust (CQ*D/CT)
    motor_tau_up_s: float = 0.0125       # PX4 Gazebo iris timeConstantUp / Down
    motor_tau_down_s: float = 0.025
    idle_command: float = 0.1            # armed idle spin (PX4 PWM_MAIN_MIN-like), as rotor speed fraction
    gear_height_m: float = 0.12          # CG above the skid contact points
    # Battery: 3S 5100 mAh LiPo as on the Iris.
    battery_cells: int = 3
    battery_capacity_mah: float = 5100.0
    cell_v_full: float = 4.2
    cell_v_empty: float = 3.5
    internal_resistance_ohm: float = 0.02
    avionics_power_w: float = 5.0
    figure_of_merit: float = 0.6
    motor_efficiency: float = 0.8

    @property
    def max_thrust_n(self) -> float:
        d = 2.0 * self.rotor_radius_m
        return self.thrust_coeff * AIR_DENSITY * self.max_rev_per_s ** 2 * d ** 4

    @property
    def rotor_area_m2(self) -> float:
        return math.pi * self.rotor_radius_m ** 2


class Motors:
    """Per-rotor first-order lag on normalised rotor speed; thrust goes with its square."""

    def __init__(self, p: QuadParams):
        self.p = p
        self.speed = [0.0] * len(p.rotors)      # normalised rotor speed 0..1
        self.thrust = [0.0] * len(p.rotors)     # N
        self._tmax = p.max_thrust_n
        self._up = self._down = 0.0
        self._dt = -1.0
        self._spins = [p.torque_per_thrust_m * r[2] for r in p.rotors]
        self.yaw_torque_nm = 0.0   # summed reaction torque of the rotors about +z body (FRD), N m

    def step(self, dt: float, command: list[float]) -> None:
        """Advance the rotors by dt towards ``command`` (normalised rotor speeds, clipped to 0..1)."""
        if dt != self._dt:
            self._dt = dt
            self._up = 1.0 - math.exp(-dt / self.p.motor_tau_up_s)
            self._down = 1.0 - math.exp(-dt / self.p.motor_tau_down_s)
        speed, thrust, tmax, spins = self.speed, self.thrust, self._tmax, self._spins
        yaw = 0.0
        for i, c in enumerate(command):
            c = 0.0 if not c > 0.0 else (1.0 if c > 1.0 else c)
            s = speed[i]
            s += (c - s) * (self._up if c > s else self._down)
            speed[i] = s
            t = tmax * s * s
            thrust[i] = t
            yaw += spins[i] * t
        self.yaw_torque_nm = yaw

    def stop(self) -> None:
        for i in range(len(self.speed)):
            self.speed[i] = 0.0
            self.thrust[i] = 0.0
        self.yaw_torque_nm = 0.0


@dataclass
class Battery:
    """Coulomb-counting LiPo with a linear open-circuit voltage and an internal resistance.

    Rotor power is momentum-theory induced power over figure of merit and motor efficiency, which puts
    an Iris-class hover at about 25 A and a full pack at 11-12 minutes of hover.
    """

    p: QuadParams
    remaining: float = 1.0          # state of charge 0..1
    current_a: float = 0.0
    voltage_v: float = field(default=0.0)
    consumed_mah: float = 0.0

    def __post_init__(self) -> None:
        self.voltage_v = self.open_circuit_v()
        self._k = 1.0 / (math.sqrt(2.0 * AIR_DENSITY * self.p.rotor_area_m2)
                         * self.p.figure_of_merit * self.p.motor_efficiency)

    def open_circuit_v(self) -> float:
        p = self.p
        return p.battery_cells * (p.cell_v_empty + (p.cell_v_full - p.cell_v_empty) * max(0.0, self.remaining))

    def step(self, dt: float, rotor_thrusts: list[float], armed: bool, capacity_mah: float) -> None:
        power = self.p.avionics_power_w
        if armed:
            k = self._k
            power += sum(k * t * math.sqrt(t) for t in rotor_thrusts if t > 0.0)
        v_oc = self.open_circuit_v()
        self.current_a = power / max(v_oc, 1.0)
        self.voltage_v = max(0.0, v_oc - self.current_a * self.p.internal_resistance_ohm)
        used = self.current_a * dt / 3.6  # mAh
        self.consumed_mah += used
        self.remaining = max(0.0, self.remaining - used / max(capacity_mah, 1.0))
