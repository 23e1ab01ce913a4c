"""The JSBSim rigid body of one quadrotor: rotor forces in, state out, ground contact on terrain.

Units at this interface: SI, world ENU metres for position/velocity, NED/FRD radians for attitude and
body rates (PX4's conventions). JSBSim's own feet, pounds-force and WGS84 stay inside this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import jsbsim

from ..geo import JsbsimGrid
from .model import GRAVITY, NM_TO_LBFFT, N_TO_LBF, Motors, QuadParams

FT = 0.3048
PENETRATION_M = 0.3   # terrain this far above the feet in one step is a collision, not a landing
AIRCRAFT_ROOT = Path(__file__).resolve().parent   # holds aircraft/d3arc_quad/d3arc_quad.xml
AIRCRAFT_NAME = "d3arc_quad"

# JSBSim prints a banner per FGFDMExec unless its static debug level is lowered first.
jsbsim.FGJSBBase().debug_lvl = 0


@dataclass
class BodyState:
    """Rigid-body state after the last step (world ENU position/velocity, NED attitude, FRD rates)."""
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0     # east m/s
    vy: float = 0.0     # north m/s
    vz: float = 0.0     # up m/s
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0    # NED heading, rad, 0 = north
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0
    ground_z: float = 0.0   # terrain height under the vehicle
    on_ground: bool = True  # any foot in contact


class QuadBody:
    """One quadrotor in JSBSim. ``step(dt, motor_commands)`` advances it by exactly one JSBSim frame."""

    def __init__(self, params: QuadParams, x: float, y: float, yaw_deg: float,
                 terrain: Callable[[float, float], float], dt: float, grid: JsbsimGrid | None = None):
        self.params = params
        self.dt = dt
        self.grid = grid or JsbsimGrid()
        self.terrain = terrain
        self.motors = Motors(params)
        self.state = BodyState()
        self._last_good = (x, y, 0.0)
        self.frozen = False   # a crashed vehicle that has come to rest stops integrating
        self.collided = False  # flew into terrain (see PENETRATION_M)
        self.diverged = False  # the integration blew up: never expected, handled as a crash
        fdm = jsbsim.FGFDMExec(str(AIRCRAFT_ROOT), None)
        fdm.set_debug_level(0)
        fdm.set_aircraft_path("aircraft")
        if not fdm.load_model(AIRCRAFT_NAME):
            raise RuntimeError(f"JSBSim could not load {AIRCRAFT_NAME} from {AIRCRAFT_ROOT / 'aircraft'}")
        fdm.set_dt(dt)
        self.fdm = fdm
        pm = fdm.get_property_manager()
        node = pm.get_node
        self._rotor_nodes = [node(f"external_reactions/rotor{i + 1}/magnitude") for i in range(len(params.rotors))]
        self._yaw_node = node("external_reactions/rotor_yaw/magnitude-lbsft")
        self._terrain_node = node("position/terrain-elevation-asl-ft")
        names = ["position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-meters",
                 "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
                 "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
                 "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec"]
        self._state_nodes = [node(n) for n in names]
        self._wow_nodes = [node(f"gear/unit[{i}]/WOW") for i in range(4)]
        self._accel_nodes = [node(f"accelerations/a-pilot-{a}-ft_sec2") for a in "xyz"]
        self._terrain_set = math.nan
        self.reset(x, y, yaw_deg)

    def reset(self, x: float, y: float, yaw_deg: float) -> None:
        """Place the vehicle at rest on the terrain at (x, y) with heading yaw_deg."""
        fdm = self.fdm
        gz = self._terrain_at(x, y)
        lat, lon, _ = self.grid.to_geodetic_rad(x, y, gz)
        fdm["ic/lat-geod-rad"] = lat
        fdm["ic/long-gc-rad"] = lon
        fdm["ic/terrain-elevation-ft"] = (self.grid.alt0_m + gz) / FT
        # Start with the feet just touching so the gear springs settle without a bounce.
        fdm["ic/h-agl-ft"] = (self.params.gear_height_m + 0.004) / FT
        fdm["ic/psi-true-deg"] = yaw_deg % 360.0
        for k in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec",
                  "ic/phi-deg", "ic/theta-deg"):
            fdm[k] = 0.0
        fdm.run_ic()
        self._terrain_set = gz
        self.motors.stop()
        self.frozen = self.collided = self.diverged = False
        self._read(gz)

    def _terrain_at(self, x: float, y: float) -> float:
        try:
            h = float(self.terrain(x, y))
        except Exception:   # a world that cannot answer must not stop the physics
            return self.state.ground_z
        return h if math.isfinite(h) else self.state.ground_z

    def step(self, commands: list[float]) -> BodyState:
        s = self.state
        if self.frozen:
            return s
        gz = self._terrain_at(s.x, s.y)
        if gz + self.params.gear_height_m - s.z > PENETRATION_M:
            # Terrain stands above the feet by more than a landing ever compresses the gear: the body
            # has flown into a slope or a cliff. JSBSim's gear springs would answer that with an
            # enormous force in one step; report the collision and stop on the surface instead.
            s.ground_z = gz
            self.collided = True
            self.freeze()
            return s
        if gz != self._terrain_set:
            self._terrain_set = gz
            self._terrain_node.set_double_value((self.grid.alt0_m + gz) / FT)
        m = self.motors
        m.step(self.dt, commands)
        for n, t in zip(self._rotor_nodes, m.thrust):
            n.set_double_value(t * N_TO_LBF)
        self._yaw_node.set_double_value(m.yaw_torque_nm * NM_TO_LBFFT)
        self.fdm.run()
        self._read(gz)
        if not (abs(s.vx) + abs(s.vy) + abs(s.vz) < 300.0 and abs(s.p) + abs(s.q) + abs(s.r) < 300.0
                and math.isfinite(s.x + s.y + s.z + s.roll + s.pitch + s.yaw)):
            self.diverged = True
            self.freeze()
        return s

    def _read(self, gz: float) -> None:
        s0 = self.state
        if math.isfinite(s0.x + s0.y + s0.z):
            self._last_good = (s0.x, s0.y, s0.z)
        (lat, lon, alt, vn, ve, vd, phi, theta, psi, p, q, r) = [n.get_double_value() for n in self._state_nodes]
        s = self.state
        s.x, s.y, s.z = self.grid.to_local(lat, lon, alt)
        s.vx, s.vy, s.vz = ve * FT, vn * FT, -vd * FT
        s.roll, s.pitch, s.yaw = phi, theta, psi
        s.p, s.q, s.r = p, q, r
        s.ground_z = gz
        s.on_ground = any(w.get_double_value() > 0.5 for w in self._wow_nodes)

    def specific_force(self) -> tuple[float, float, float]:
        """What an accelerometer at the CG reads, body FRD, m/s^2 (-g on z at rest): JSBSim's pilot-point
        acceleration, the pilot point being the CG in this airframe."""
        if self.frozen:
            return 0.0, 0.0, -GRAVITY
        x, y, z = (n.get_double_value() * FT for n in self._accel_nodes)
        return x, y, z

    def freeze(self) -> None:
        """Stop integrating: the vehicle stays where it came to rest (crashed). A body that ended
        inside rising terrain is put back on its surface rather than left to the gear springs, which
        would fling it out."""
        self.motors.stop()
        self.frozen = True
        s = self.state
        s.vx = s.vy = s.vz = s.p = s.q = s.r = 0.0
        if not all(map(math.isfinite, (s.x, s.y, s.z))):
            s.x, s.y, s.z = self._last_good
        if not all(map(math.isfinite, (s.roll, s.pitch, s.yaw))):
            s.roll = s.pitch = 0.0
            s.yaw = 0.0
        if self.height_above_ground < 0.0:
            s.z = s.ground_z + self.params.gear_height_m

    @property
    def height_above_ground(self) -> float:
        """Height of the feet above the terrain under the CG (0 when standing)."""
        return self.state.z - self.state.ground_z - self.params.gear_height_m
