"""One simulated vehicle: physics body + flight controller + commander + navigator + gimbal + battery +
LiDAR + its MAVLink endpoint, stepped on the simulation clock.

``Vehicle.step()`` advances exactly one physics frame (``dt``). Slower loops (navigator, commander,
telemetry, MAVLink input) run every ``SLOW_EVERY`` frames, as PX4 runs its modules at lower rates
than the rate controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from d3arc.angles import wrap_deg
from d3arc.geo import GeoFrame

from ..control import ControlLimits, FlightController, Setpoint
from ..physics import Battery, QuadBody, QuadParams
from ..physics.model import GRAVITY
from ..sensors.lidar import SCAN_BINS, sector_minima
from . import flavour as F
from .commander import INFO, Commander
from .failures import Failures
from .follow import FollowTarget
from .gimbal import Gimbal
from .mission import FENCE, MISSION, POSITION_COMMANDS, MissionStore, fence_shapes, shape_contains
from .navigator import Navigator
from .params import ParamStore

SLOW_EVERY = 4            # 200 Hz physics -> 50 Hz navigator/commander/telemetry
CRASH_SPEED = 3.0         # m/s: touching terrain faster than this breaks the airframe
CRASH_TILT = math.radians(70.0)
BODY_RADIUS = 0.35        # m: rotor tips from the centre; a tree or slope this near is a collision


@dataclass
class VehicleConfig:
    index: int
    sysid: int
    spawn: tuple[float, float, float]      # world ENU, on the ground
    yaw_deg: float = 0.0


class Vehicle:
    def __init__(self, vc: VehicleConfig, config, world, flavour: F.Flavour = F.PX4, dt: float = 1.0 / 200.0,
                 lidar=None, wall_clock=None, geo: GeoFrame | None = None, box_fence: bool = True):
        import time
        self.vc = vc
        self.index, self.sysid = vc.index, vc.sysid
        self.config = config
        self.world = world
        self.flavour = flavour
        self.dt = dt
        self.geo = geo or GeoFrame()
        self.params = ParamStore(flavour.param_defs(config))
        sys_key = "MAV_SYS_ID" if flavour.name == "px4" else "SYSID_THISMAV"
        self.params.values[sys_key] = vc.sysid
        self.qp = QuadParams(mass_kg=config.physical.mass_kg, rotor_radius_m=config.physical.propeller_radius_m)
        self._terrain_cache = (math.nan, math.nan, float(vc.spawn[2]))
        self.body = QuadBody(self.qp, vc.spawn[0], vc.spawn[1], vc.yaw_deg, self.terrain_at, dt)
        self.limits = ControlLimits()
        self.controller = FlightController(self.qp, self.limits)
        self.controller.reset(self.body.state.yaw)
        self.battery = Battery(self.qp)
        self.gimbal = Gimbal()
        self.mission = MissionStore()
        self._fence_cache: tuple = (None, ([], []))    # (the fence list parsed, its shapes)
        self.commander = Commander(self, wall_clock or time.monotonic)
        self.failures = Failures(self)
        self.follow = FollowTarget(self, wall_clock or time.monotonic)
        self.navigator = Navigator(self)
        self.lidar = lidar
        n_lidar = lidar.count if lidar is not None else config.sensing.lidar_count
        self.lidar_max = lidar.max_range if lidar is not None else config.sensing.lidar_range_m
        self.lidar_ranges = [self.lidar_max] * n_lidar       # per sensor: the nearest in its sector
        self.lidar_scan = [self.lidar_max] * SCAN_BINS      # every ray of the scan (OBSTACLE_DISTANCE)
        # The downward distance sensor (None without one): terrain or tree top below, up to lidar_max.
        self.range_down = self.lidar_max if config.sensing.rangefinder_down else None
        self._lidar_key = None
        # The world box as a fence (a mission's, which the scenario sets), or none (a standalone
        # flight-sim, as PX4 SITL: the vehicle may fly beyond the modelled land).
        b = world.bounds
        self.fence_lo = tuple(float(v) for v in b.lo) if box_fence else (-math.inf,) * 3
        self.fence_hi = tuple(float(v) for v in b.hi) if box_fence else (math.inf,) * 3
        s = self.body.state
        self.origin = (s.x, s.y, vc.spawn[2])           # local NED origin: the spawn point on the ground
        self.home = (s.x, s.y, vc.spawn[2])
        self.home_valid = False
        self.has_flown = False
        self.takeoff_override_m = math.nan   # NAV_TAKEOFF's own altitude, for the next take-off only
        # The last MANUAL_CONTROL sticks, normalised to -1..1 (pitch forward, roll right, throttle with
        # 0 at the centre, yaw right), and the simulated time they came at.
        self.sticks: tuple[float, float, float, float] | None = None
        self.sticks_t = -math.inf
        self.t = 0.0
        self._frame = 0
        self.endpoint = None                            # set by the MAVLink endpoint that owns it
        self.statustexts: list[tuple[int, str]] = []    # kept for tests and the app's console
        self.params.on_change(self._param_changed)
        self._apply_params()

    # -- world -----------------------------------------------------------------------------------
    def terrain_at(self, x: float, y: float) -> float:
        cx, cy, h = self._terrain_cache
        # The terrain grid is 1 m; within 0.2 m the cached height is as good as a fresh query.
        if abs(x - cx) < 0.2 and abs(y - cy) < 0.2:
            return h
        try:
            h = float(self.world.terrain_height(x, y))
        except Exception:
            return h
        if not math.isfinite(h):
            return self._terrain_cache[2]
        self._terrain_cache = (x, y, h)
        return h

    def inside_fence(self, x: float, y: float, z: float, margin: float = 0.0) -> bool:
        lo, hi = self.fence_lo, self.fence_hi
        if not (lo[0] + margin <= x <= hi[0] - margin and lo[1] + margin <= y <= hi[1] - margin
                and z <= hi[2] - margin):
            return False
        return self._uploaded_fence_ok(x, y) and self._px4_fence_ok(x, y, z)

    def _uploaded_fence_ok(self, x: float, y: float) -> bool:
        """The fence a client uploaded (MAV_MISSION_TYPE_FENCE), as PX4's Geofence checks it: inside
        one inclusion polygon or circle when there is any, outside every exclusion. Off with GF_ACTION 0
        (ArduPilot: FENCE_ENABLE 0)."""
        items = self.mission.items(FENCE)
        if not items:
            return True
        on = self.params.get("GF_ACTION", 2) if self.flavour.name == "px4" else self.params.get("FENCE_ENABLE", 1)
        if not on:
            return True
        if self._fence_cache[0] is not items:
            self._fence_cache = (items, fence_shapes(items, self.geo))
        inclusions, exclusions = self._fence_cache[1]
        if any(shape_contains(sh, x, y) for sh in exclusions):
            return False
        return not inclusions or any(shape_contains(sh, x, y) for sh in inclusions)

    def _px4_fence_ok(self, x, y, z) -> bool:
        if self.flavour.name != "px4":
            return True
        p = self.params
        hor, ver = p.get("GF_MAX_HOR_DIST", 0.0), p.get("GF_MAX_VER_DIST", 0.0)
        hx, hy, hz = self.home
        if hor > 0 and math.hypot(x - hx, y - hy) > hor:
            return False
        if ver > 0 and z - hz > ver:
            return False
        return True

    def fence_clamp(self, x: float, y: float, z: float, margin: float = 1.0):
        """The nearest point inside the world box (margin m from its walls) to a target."""
        lo, hi = self.fence_lo, self.fence_hi
        x = min(max(x, lo[0] + margin), hi[0] - margin)
        y = min(max(y, lo[1] + margin), hi[1] - margin)
        z = min(z, hi[2] - margin)
        return x, y, z

    @property
    def applied_seq(self) -> int:
        """How many MAVLink packets of its companion (the API link's sender) this vehicle has applied,
        counted as the sender counts them (see MavlinkEndpoint._count_applied); the lockstep gate."""
        return self.endpoint.applied_seq if self.endpoint is not None else 0

    def position(self):
        s = self.body.state
        return s.x, s.y, s.z

    # -- derived numbers -------------------------------------------------------------------------
    @property
    def takeoff_alt_m(self) -> float:
        if self.flavour.name == "px4":
            return self.params.get("MIS_TAKEOFF_ALT", 2.5)
        return self._guided_takeoff_alt if hasattr(self, "_guided_takeoff_alt") else 2.5

    def hover_thrust_n(self) -> float:
        return self.qp.mass_kg * GRAVITY

    def battery_thresholds(self):
        p = self.params
        if self.flavour.name == "px4":
            return p.get("BAT_LOW_THR", 0.15), p.get("BAT_CRIT_THR", 0.07), p.get("BAT_EMERGEN_THR", 0.05)
        cap = max(1.0, p.get("BATT_CAPACITY", 5100))
        return p.get("BATT_LOW_MAH", 765) / cap, p.get("BATT_CRT_MAH", 357) / cap, 0.03

    def battery_emergency_thr(self) -> float:
        return self.battery_thresholds()[2]

    def battery_capacity_mah(self) -> float:
        key = "BAT1_CAPACITY" if self.flavour.name == "px4" else "BATT_CAPACITY"
        cap = self.params.get(key, 5100.0)
        return cap if cap > 0 else 5100.0

    def wants_to_fly(self) -> bool:
        """The active setpoint asks to leave the ground (climb above the current height)."""
        c = self.commander
        if not c.armed or c.crashed:
            return False
        if c.mode == F.LAND or (c.mode == F.RTL and self.navigator.phase == "land"):
            return False
        if c.mode in F.MANUAL_LIKE or (c.mode == F.HOLD and c.landed):
            return False
        if (self.flavour.name == "ardupilot" and c.mode == F.GUIDED and c.landed
                and self.navigator.phase != "guided_takeoff"):
            return False   # ArduCopter's GUIDED idles on the ground (land_complete) until a NAV_TAKEOFF
        sp = self.navigator.sp
        s = self.body.state
        if sp.is_attitude:
            return sp.thrust * self.qp.max_thrust_n * len(self.qp.rotors) > 0.9 * self.hover_thrust_n()
        if sp.d == sp.d:
            return -sp.d > s.z + 0.2
        if sp.vd == sp.vd:
            return sp.vd < -0.1
        return False

    def _param_changed(self, name: str, value: float) -> None:
        self._apply_params()

    def _apply_params(self) -> None:
        p, lim = self.params, self.limits
        if self.flavour.name == "px4":
            lim.xy_speed = p["MPC_XY_VEL_MAX"]
            lim.z_speed_up = p["MPC_Z_VEL_MAX_UP"]
            lim.z_speed_down = p["MPC_Z_VEL_MAX_DN"]
            lim.xy_accel = p["MPC_ACC_HOR"]
            lim.z_accel = p["MPC_ACC_UP_MAX"]
            lim.tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
            lim.yaw_rate_max = math.radians(p["MPC_YAWRAUTO_MAX"])
            lim.rollpitch_rate_max = math.radians(min(p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"]))
            lim.thrust_min, lim.thrust_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
            self.gimbal.pitch_rate_max = p["MNT_RATE_PITCH"]
            self.gimbal.yaw_rate_max = p["MNT_RATE_YAW"]
        else:
            lim.xy_speed = p["WPNAV_SPEED"] / 100.0
            lim.z_speed_up = p["WPNAV_SPEED_UP"] / 100.0
            lim.z_speed_down = p["WPNAV_SPEED_DN"] / 100.0
            lim.xy_accel = p["WPNAV_ACCEL"] / 100.0
            lim.tilt_max = math.radians(p["ANGLE_MAX"] / 100.0)
            lim.yaw_rate_max = math.radians(p["ATC_SLEW_YAW"] / 100.0)

    # -- events from commander / navigator --------------------------------------------------------
    def statustext(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))
        del self.statustexts[:-50]
        if self.endpoint is not None:
            self.endpoint.send_statustext(severity, text)

    def on_gps_fix(self, t: float) -> None:
        self.home_valid = True
        self.statustext(INFO, "Home position set")
        if self.endpoint is not None:
            self.endpoint.send_home()

    def on_armed(self, t: float) -> None:
        s = self.body.state
        # PX4 sets home where it arms.
        self.home = (s.x, s.y, s.z - self.qp.gear_height_m)
        self.has_flown = False
        self.controller.reset(s.yaw)
        self.navigator.enter(self.commander.mode)
        if self.endpoint is not None:
            self.endpoint.send_home()

    def on_landed(self, t: float) -> None:
        self.statustext(INFO, "Landing detected")
        c = self.commander
        if self.flavour.name == "ardupilot" and c.mode in (F.LAND, F.RTL):
            c.disarm(t, True, "landing")

    def on_crash(self, t: float) -> None:
        self.body.motors.stop()
        if self.body.height_above_ground < -0.05:
            self.body.freeze()

    def on_navigator_event(self, what: str) -> None:
        c = self.commander
        t = self.t
        if what == "takeoff_done":
            self.statustext(INFO, "Takeoff complete")
            if c.mode == F.TAKEOFF:
                target = self.navigator.sp.copy()
                c.set_mode(F.HOLD, t, internal=True)
                self.navigator.sp = target     # loiter at the take-off point, not where the climb was braked
        elif what == "mission_done":
            self.statustext(INFO, "Mission finished, loitering")
        elif what == "mission_rtl":
            c.set_mode(F.RTL, t, internal=True)
        elif what == "mission_land":
            c.set_mode(F.LAND, t, internal=True)

    def mission_problem(self) -> str:
        items = self.mission.items(MISSION)
        if not items:
            return "Mission rejected: no mission available"
        for it in items:
            if it["command"] in POSITION_COMMANDS and not (it["x"] == 0 and it["y"] == 0):
                x, y, z = self.navigator.item_position(it)
                if not self.inside_fence(x, y, z):
                    return f"Mission rejected: item {it['seq']} is outside the geofence"
        return ""

    def send_mission_current(self) -> None:
        if self.endpoint is not None:
            self.endpoint.send_mission_current()

    def send_mission_reached(self, seq: int) -> None:
        if self.endpoint is not None:
            self.endpoint.send_mission_reached(seq)

    # -- the step --------------------------------------------------------------------------------
    def step(self) -> None:
        """One physics frame; every SLOW_EVERY frames also the navigator, commander and I/O."""
        dt = self.dt
        c = self.commander
        self._frame += 1
        slow = self._frame % SLOW_EVERY == 0
        s = self.body.state
        if slow:
            sdt = dt * SLOW_EVERY
            if self.endpoint is not None:
                self.endpoint.poll(self.t)
            c.update(sdt, self.t)
            self.navigator.update(sdt, c.mode, self.t)
            self.limits.xy_speed = self.navigator.cruise() if self.flavour.name == "px4" else self.limits.xy_speed
            g = self.gimbal
            if g.roi_next:
                g.roi = self.navigator.target_point()
            g.step(sdt, math.degrees(s.yaw), (s.x, s.y, s.z) if g.roi is not None else None)
            self.battery.step(sdt, self.body.motors.thrust, c.armed, self.battery_capacity_mah())
        if c.crashed or c.terminated:
            if not self.body.frozen:
                self.body.step([0.0] * 4)
                if c.crashed and s.on_ground and abs(s.vz) < 0.2:
                    self.body.freeze()
        elif c.armed:
            flying = not c.landed or self.wants_to_fly()
            if not c.landed:
                self.has_flown = True
            cmd = self.controller.update(dt, s, self.navigator.sp, flying)
            self.body.step(self.failures.apply_motors(cmd))
        else:
            self.body.step(self.controller.off)
        self.t += dt
        if not c.crashed:
            self._check_crash()
        if slow and self.endpoint is not None:
            self.endpoint.stream(self.t)

    def _check_crash(self) -> None:
        s = self.body.state
        b = self.body
        if b.collided or b.diverged:
            self.commander.crash(self.t, "terrain collision" if b.collided else "physics diverged")
            return
        if s.on_ground or b.height_above_ground < 0.0:
            speed = math.sqrt(s.vx * s.vx + s.vy * s.vy + s.vz * s.vz)
            tilt = math.acos(max(-1.0, min(1.0, math.cos(s.roll) * math.cos(s.pitch))))
            if speed > CRASH_SPEED:
                self.commander.crash(self.t, f"terrain impact at {speed:.1f} m/s")
            elif tilt > CRASH_TILT:
                self.commander.crash(self.t, "vehicle tipped over on terrain")
            elif b.height_above_ground < -0.25:
                # The CG sank into terrain that rose under it faster than the gear can take: a slope hit.
                self.commander.crash(self.t, "terrain collision")
        # The airframe against the world's geometry, in the air, at the autopilot's rate (0.1 m at 5 m/s).
        # Never a sensor reading: a LiDAR's downward beams see the ground under a landing vehicle.
        if self._frame % SLOW_EVERY == 0 and not self.commander.landed:
            hit = self.world.body_contact(s.x, s.y, s.z, BODY_RADIUS, self.qp.gear_height_m)
            if hit:
                self.commander.crash(self.t, "collision with a tree" if hit == "tree" else "terrain collision")

    def lidar_pose(self):
        """(origin ENU, body yaw in degrees) of this vehicle's LiDAR scan now, or None without a LiDAR
        or when it has not moved since the last scan. The simulation scans every vehicle in one world
        query (``World.lidar_scans``), then hands the ranges back through ``set_lidar_ranges``."""
        if self.lidar is None:
            return None
        s = self.body.state
        yaw_deg = math.degrees(s.yaw)
        key = (s.x, s.y, s.z, yaw_deg)
        last = self._lidar_key
        # Standing or hovering in place: the same beams give the same ranges, skip the cast.
        if last is not None and abs(key[0] - last[0]) < 0.05 and abs(key[1] - last[1]) < 0.05 \
                and abs(key[2] - last[2]) < 0.05 and abs(wrap_deg(key[3] - last[3])) < 0.5:
            return None
        self._lidar_key = key
        return (s.x, s.y, s.z), yaw_deg

    def set_lidar_ranges(self, scan, down: float | None = None) -> None:
        """Take the SCAN_BINS bin ranges of one scan (``lidar_pose``); each sensor reads its sector's nearest.
        ``down``: the downward sensor's range cast from the same pose (kept if None)."""
        self.lidar_scan = [float(v) if math.isfinite(v) else self.lidar_max for v in scan]
        self.lidar_ranges = [float(v) for v in sector_minima(self.lidar_scan, len(self.lidar_ranges))]
        if down is not None and self.range_down is not None:
            self.range_down = float(down) if math.isfinite(down) else self.lidar_max

    # -- setpoints from the link -----------------------------------------------------------------
    def local_to_world(self, n: float, e: float, d: float):
        ox, oy, oz = self.origin
        return ox + e, oy + n, oz - d

    def world_to_local(self, x: float, y: float, z: float):
        ox, oy, oz = self.origin
        return y - oy, x - ox, oz - z

    @property
    def has_mount(self) -> bool:
        """Whether the autopilot drives a gimbal. ArduPilot only with a mount configured (MNT1_TYPE != 0;
        Copter SITL's default is 0): without one it fails every mount command, as the firmware does."""
        return self.flavour.name != "ardupilot" or int(self.params.get("MNT1_TYPE", 1)) != 0

    def offboard_setpoint(self, sp: Setpoint) -> None:
        self.navigator.set_offboard(sp)
        self.commander.note_offboard_setpoint()

    def camera_pose(self):
        """(x, y, z) ENU, heading deg (NED), gimbal pitch deg (0 horizon, -90 down), gimbal yaw deg (NED)."""
        s = self.body.state
        heading = math.degrees(s.yaw) % 360.0
        return (s.x, s.y, s.z), heading, self.gimbal.pitch, (heading + self.gimbal.yaw_rel) % 360.0
