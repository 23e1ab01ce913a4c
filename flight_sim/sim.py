"""The simulation: N vehicles in one world on one clock.

``Simulation.step_until(t)`` is the one step loop: it advances every vehicle's physics, autopilot and
MAVLink I/O in fixed frames of ``dt`` up to simulated time ``t``. Free-running (``run``) drives it from
the wall clock times a speed factor, or as fast as the CPU allows; a lockstep time master can drive the
same method with the times it grants.

Vehicles meet only through collisions between their airframes. When a call to ``step_until`` is short
enough that no two vehicles can come near each other within it (``_cannot_meet``), the lockstep master
may have each vehicle run the call's frames alone (``order`` / ``on_vehicle_done``): every vehicle then
goes through exactly the frames, LiDAR casts and packets it would have had interleaved with the others,
and the master can let that vehicle's agent go on while the next vehicle steps.

Step rate: 200 Hz. The motors' time constants are 12.5/25 ms and the rate loop's bandwidth is about
20 rad/s; 5 ms frames keep >= 2.5 frames per motor time constant and 60 per rate-loop period, and the
gear springs (about 45 rad/s) integrate stably. 200 Hz also divides into PX4's 50 Hz module rate.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from d3arc.geo import GeoFrame, world_origin

from .autopilot import flavour as F
from .autopilot.endpoint import MavlinkEndpoint
from .autopilot.links import Tlog, UdpLink
from .autopilot.vehicle import Vehicle, VehicleConfig
from .geo import AnchoredGeoFrame
from .physics.model import GRAVITY
from .sensors.lidar import down_world, scan_world

log = logging.getLogger("flight_sim")

DT = 1.0 / 200.0
# At most this many frames' packets wait for a datagram on a long step_until (100 ms simulated).
TX_FRAMES = 20
VEHICLE_RADIUS_M = 0.3    # rotor tips of an Iris-class frame from its centre
# Stepped alone, two vehicles must stay this much further apart than their rotor tips could reach.
APART_MARGIN_M = 1.0


@dataclass
class Ports:
    base: int = 14540          # vehicle i sends to base + i (MAVSDK/agent side)
    listen: int = 14580        # vehicle i listens on listen + i
    gcs: int = 14550           # shared GCS port every vehicle also sends to; 0 = none
    gcs_bind: int = 18570      # vehicle i's GCS link binds gcs_bind + i


def load_kernels() -> None:
    """Compile, or load from numba's cache, the world's and the flight control's kernels now."""
    from .control import kernels as control_kernels
    from .world import kernels as world_kernels
    world_kernels.compile_all()
    control_kernels.compile_all()


def make_lidar(world, config):
    from .sensors.lidar import Lidar
    return Lidar.from_config(world, config)


def spawn_points(world, n: int, spacing: float = 4.0) -> list[tuple[float, float, float]]:
    """n ground points near the base station, apart from each other."""
    try:
        pts = world.spawn_points(n)
        if len(pts) >= n:
            return [tuple(float(c) for c in p[:3]) for p in pts[:n]]
    except Exception as e:   # fall back to a ring when the world cannot place them
        log.warning("world.spawn_points(%d) failed (%s); spawning on a ring round the base station", n, e)
    bx, by = [float(c) for c in world.base_station[:2]]
    r = max(spacing, spacing * n / (2 * math.pi))
    out = []
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = bx + r * math.cos(a), by + r * math.sin(a)
        out.append((x, y, float(world.terrain_height(x, y))))
    return out


class Simulation:
    def __init__(self, config, n_vehicles: int = 1, flavour: str = "px4", world=None, ports: Ports | None = None,
                 spawn: list[tuple[float, float]] | None = None, tlog_dir: str | Path | None = None,
                 network: bool = True, dt: float = DT, wall_clock=time.monotonic, standalone: bool = False):
        if world is None:
            from .world import World
            world = World.from_config(config)
        self.config = config
        self.world = world
        self.flavour = F.FLAVOURS[flavour]
        self.dt = dt
        self.ports = ports or Ports()
        self.t = 0.0
        self._frame = 0
        self.epoch_unix = time.time()
        self.lidar = make_lidar(world, config)
        if spawn:
            lo, hi = world.bounds.lo, world.bounds.hi
            for x, y in spawn:
                if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
                    raise ValueError(f"spawn point ({x:g}, {y:g}) is outside the world box "
                                     f"x {lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g} m")
            pts = [(float(x), float(y), float(world.terrain_height(x, y))) for x, y in spawn[:n_vehicles]]
            pts += spawn_points(world, n_vehicles)[len(pts):]
        else:
            pts = spawn_points(world, n_vehicles)
        self.vehicles: list[Vehicle] = []
        self.endpoints: list[MavlinkEndpoint] = []
        self._closing = threading.Event()
        self._keepalive: threading.Thread | None = None
        if tlog_dir is not None:
            Path(tlog_dir).mkdir(parents=True, exist_ok=True)
        salt = int(self.epoch_unix * 1000) & 0xFFFFF
        # Standalone (no mission), as PX4 SITL: vehicle 0 at the scenario's origin (PX4's default home
        # by default), no fence but what a client uploads or sets. A mission keeps the world's frame
        # (its origin there) and its box.
        self.standalone = standalone
        origin = world_origin(config.world)
        self.geo = AnchoredGeoFrame(pts[0], origin) if standalone and pts else GeoFrame(*origin)
        try:
            for i, p in enumerate(pts):
                vc = VehicleConfig(index=i, sysid=i + 1, spawn=p, yaw_deg=0.0)
                v = Vehicle(vc, config, world, self.flavour, dt, lidar=self.lidar, wall_clock=wall_clock,
                            geo=self.geo, box_fence=not standalone)
                self.vehicles.append(v)
                links = []
                if network:
                    links.append(UdpLink(self.ports.listen + i, self.ports.base + i, "api"))
                    if self.ports.gcs:
                        links.append(UdpLink(self.ports.gcs_bind + i, self.ports.gcs, "gcs"))
                tlog = Tlog(Path(tlog_dir) / f"vehicle{i + 1}.tlog") if tlog_dir is not None else None
                self.endpoints.append(MavlinkEndpoint(v, links, tlog, self.epoch_unix, uid_salt=salt + i))
        except Exception:
            self.close()
            raise
        self._lidar_period = 1.0 / config.sensing.lidar_rate_hz
        # Each airframe's largest acceleration: full thrust and gravity together (_cannot_meet).
        self._max_accel = [v.qp.max_thrust_n * len(v.qp.rotors) / v.qp.mass_kg + GRAVITY for v in self.vehicles]
        self._next_lidar = 0.0
        if network:
            # Heartbeats on the wall clock while nobody steps the simulation (a lockstep master holding
            # time, a paused loop): MAVSDK would drop the vehicles after 3 s of silence. While time
            # runs, the streams' own 1 Hz heartbeats keep this thread silent.
            self._keepalive = threading.Thread(target=self._keepalive_loop, name="mavlink-keepalive", daemon=True)
            self._keepalive.start()

    def _keepalive_loop(self) -> None:
        # Often enough that a client connecting while time is held (every agent at a mission's start)
        # finds its vehicle within a fraction of a second rather than after one or two.
        while not self._closing.wait(0.1):
            for ep in self.endpoints:
                try:
                    ep.keepalive(quiet_s=0.25)
                except Exception as e:   # a closed socket at shutdown, nothing more
                    log.debug("keepalive: %s", e)

    # -- the step loop ---------------------------------------------------------------------------
    def step(self, flush: bool = True) -> None:
        """One physics frame. What it sends is queued, in order and several packets to a datagram (a
        sendto per packet was most of the link's cost), and leaves at its end; with ``flush=False`` it
        waits for a later frame's flush (``step_until``)."""
        endpoints = self.endpoints
        for ep in endpoints:
            ep.hold()
        try:
            for v in self.vehicles:
                v.step()
            self.t += self.dt
            self._frame += 1
            if self._frame % 4 == 0 and len(self.vehicles) > 1:
                self._check_collisions()
            next_lidar = self._lidar_due(self.t, self._next_lidar)
            if next_lidar is not None:
                self._next_lidar = next_lidar
                self._cast_lidar()
        finally:
            if flush:
                for ep in endpoints:
                    ep.flush()

    def _check_collisions(self) -> None:
        """Two airframes closer than two body radii have hit each other: both crash."""
        vs = self.vehicles
        lim = 2.0 * VEHICLE_RADIUS_M
        for i in range(len(vs)):
            a = vs[i]
            ax, ay, az = a.position()
            for j in range(i + 1, len(vs)):
                b = vs[j]
                bx, by, bz = b.position()
                if abs(ax - bx) < lim and abs(ay - by) < lim and abs(az - bz) < lim \
                        and math.dist((ax, ay, az), (bx, by, bz)) < lim \
                        and not (a.commander.landed and b.commander.landed):
                    for v, other in ((a, b), (b, a)):
                        v.commander.crash(self.t, f"collision with vehicle {other.sysid}")

    def step_until(self, t_sim: float, order: list[int] | None = None,
                   on_vehicle_done: Callable[[int], None] | None = None) -> None:
        """Run physics, autopilots and MAVLink I/O in whole frames until the clock reaches t_sim.

        What the frames send leaves when the call returns, and every ``TX_FRAMES`` frames on a long
        call. Nobody on the wire can tell: a lockstep client's time cannot pass t_sim before the call
        returns, the packets carry the times they were made at, and the call takes a few milliseconds
        of wall time. One datagram burst per call instead of one per frame is a fraction of the
        sendto calls here and of the wake-ups of every client's receive thread.

        ``on_vehicle_done(i)`` is called once vehicle ``i`` has reached t_sim and its packets have left.
        When no two vehicles can meet before t_sim, the vehicles run their frames one after the other,
        in ``order`` (every vehicle, those not in it after it), each ``on_vehicle_done`` as early as
        its vehicle is done; otherwise they run interleaved and every call comes at the end."""
        n, casts, next_lidar, t_end = self._frames_until(t_sim)
        if on_vehicle_done is not None and n and self._cannot_meet(t_end - self.t):
            first = [i for i in (order or []) if 0 <= i < len(self.vehicles)]
            for i in dict.fromkeys(first + list(range(len(self.vehicles)))):
                self._run_alone(i, n, casts)
                on_vehicle_done(i)
            self.t, self._frame, self._next_lidar = t_end, self._frame + n, next_lidar
            return
        try:
            while self.t + 0.5 * self.dt < t_sim:
                self.step(flush=self._frame % TX_FRAMES == TX_FRAMES - 1)
        finally:
            for ep in self.endpoints:
                ep.flush()
        if on_vehicle_done is not None:
            for i in range(len(self.vehicles)):
                on_vehicle_done(i)

    def _lidar_due(self, t: float, next_lidar: float) -> float | None:
        """At a frame ending at ``t``: the LiDAR's next due time if it casts now, else None."""
        if t < next_lidar:
            return None
        next_lidar += self._lidar_period
        return t + self._lidar_period if next_lidar <= t else next_lidar

    def _frames_until(self, t_sim: float) -> tuple[int, frozenset[int], float, float]:
        """The frames a step to ``t_sim`` runs: how many, which of them (1 = the first) cast the LiDAR,
        and the LiDAR's next due time and the clock after them; the same arithmetic as ``step``."""
        t, next_lidar, n, casts = self.t, self._next_lidar, 0, []
        while t + 0.5 * self.dt < t_sim:
            t += self.dt
            n += 1
            due = self._lidar_due(t, next_lidar)
            if due is not None:
                next_lidar = due
                casts.append(n)
        return n, frozenset(casts), next_lidar, t

    def _run_alone(self, i: int, n: int, casts: frozenset[int]) -> None:
        """Vehicle ``i``'s next ``n`` frames, as ``step`` would run them for it, its packets sent at the end."""
        v, ep = self.vehicles[i], self.endpoints[i]
        try:
            for k in range(1, n + 1):
                ep.hold()
                v.step()
                if k in casts:
                    self._cast_lidar([v])
                if (self._frame + k - 1) % TX_FRAMES == TX_FRAMES - 1:
                    ep.flush()
        finally:
            ep.flush()

    def _cannot_meet(self, duration_s: float) -> bool:
        """Whether no two vehicles can come within two rotor radii of each other in the next
        ``duration_s``: each can cover at most its present speed times the time plus what full thrust
        and gravity could add to it (no wind in this world; drag only slows)."""
        vs = self.vehicles
        if len(vs) < 2:
            return True
        T = max(0.0, duration_s)
        reach, where = [], []
        for v, accel in zip(vs, self._max_accel):
            s = v.body.state
            speed = math.sqrt(s.vx * s.vx + s.vy * s.vy + s.vz * s.vz)
            if not math.isfinite(speed):
                return False
            reach.append(speed * T + 0.5 * accel * T * T)
            where.append(v.position())
        lim = 2.0 * VEHICLE_RADIUS_M + APART_MARGIN_M
        for a in range(len(vs)):
            for b in range(a + 1, len(vs)):
                if math.dist(where[a], where[b]) <= lim + reach[a] + reach[b]:
                    return False
        return True

    def _cast_lidar(self, vehicles=None) -> None:
        want = [(v, pose) for v in (self.vehicles if vehicles is None else vehicles)
                if (pose := v.lidar_pose()) is not None]
        if not want:
            return
        origins = [o for _, (o, _) in want]
        try:
            # The vehicles' scans in one world query (a compiled call per vehicle inside), and the
            # downward sensors' readings in another.
            scans = scan_world(self.world, origins, [yw for _, (_, yw) in want], self.lidar.max_range,
                               self.lidar.elevations_deg)
            downs = [None] * len(want)
            if any(v.range_down is not None for v, _ in want):
                downs = list(down_world(self.world, origins, self.lidar.max_range))
        except Exception as e:
            log.warning("LiDAR cast failed: %s", e)
            return
        for (v, _), scan, down in zip(want, scans, downs):
            v.set_lidar_ranges(scan, down)

    # -- free running ----------------------------------------------------------------------------
    def run(self, speed: float = 1.0, duration: float | None = None, should_stop=lambda: False,
            on_tick=None) -> None:
        """Free-run: ``speed`` x wall clock, or as fast as possible when speed <= 0 (or inf).
        ``duration`` in simulated seconds (None: until ``should_stop()``)."""
        fast = not (speed > 0) or math.isinf(speed)
        end = math.inf if duration is None else self.t + duration
        # The compiled kernels load from their cache on first use (~0.5 s): before the clock starts,
        # so that real time is kept from the first frame instead of lost and warned about.
        load_kernels()
        wall0, sim0 = time.monotonic(), self.t
        lag_warned = False
        chunk = 4 * self.dt
        while self.t < end - 1e-9 and not should_stop():
            if fast:
                self.step_until(min(end, self.t + chunk))
            else:
                target = min(end, sim0 + (time.monotonic() - wall0) * speed)
                if target - self.t > 0.25 * speed + chunk:
                    # Cannot keep up: run as fast as possible from here instead of spiralling behind.
                    if not lag_warned:
                        log.warning("simulation cannot keep %.1fx real time; running as fast as it can", speed)
                        lag_warned = True
                    wall0, sim0 = time.monotonic(), self.t
                    target = self.t + chunk
                if target > self.t + 0.5 * self.dt:
                    self.step_until(target)
                else:
                    time.sleep(min(0.002, max(0.0002, (self.t + self.dt - target) / speed)))
            if on_tick is not None:
                on_tick(self)

    def keepalive(self, quiet_s: float = 1.0) -> None:
        """Take in pending MAVLink at the present simulated time and keep every link's heartbeat going
        on the wall clock (one after ``quiet_s`` wall seconds without); for a loop that is holding
        simulated time (lockstep). Moves nothing."""
        for ep in self.endpoints:
            ep.poll(self.t)
            ep.keepalive(quiet_s)

    def socket_fds(self) -> tuple[int, ...]:
        """The file descriptors of every vehicle's MAVLink sockets (for a forked helper to close)."""
        return tuple(link.sock.fileno() for ep in self.endpoints for link in ep.links)

    def close(self) -> None:
        self._closing.set()
        if self._keepalive is not None and self._keepalive is not threading.current_thread():
            self._keepalive.join(timeout=2.0)
        for ep in self.endpoints:
            ep.close()
