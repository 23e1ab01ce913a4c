"""Follow-me, as PX4's AUTO_FOLLOW_TARGET mode (FlightTaskAutoFollowTarget) flies it: a ground station
sends the target's position in FOLLOW_TARGET messages (MAVSDK's follow_me plugin, QGroundControl's
follow-me), and the vehicle keeps FLW_TGT_DST metres from it at FLW_TGT_FA degrees from the target's
course (0 in front, 90 on its right, 180 behind), FLW_TGT_HT metres up, facing it, with the gimbal
on it.

What PX4 does and this does too: altitude by FLW_TGT_ALT_M (0 above home, 1 above the terrain under
the vehicle, 2 above the target), the follow angle swung round at most FLW_TGT_MAX_VEL along the circle,
the target's velocity as a feedforward, the course kept while the target stands, and holding where
it is while there is no target. Its own choices, not PX4's estimator: the target is dead-reckoned
from its last message and low-passed with a time constant of FLW_TGT_RS x 5 s (lower is more
responsive, as FLW_TGT_RS is in PX4), its velocity taken from the message where it carries one
(est_capabilities VEL) and from successive positions otherwise (MAVSDK sends positions only).
"""

from __future__ import annotations

import math

from d3arc.angles import wrap_deg, wrap_rad

from ..control import Setpoint
from .commander import WARNING

NAN = math.nan
# No FOLLOW_TARGET for this long, on the simulated and the wall clock both, and the target is lost:
# a client's 1 Hz wall-clock stream is a fraction of that in simulated time at high speed.
TARGET_TIMEOUT_S = 1.5
# Responsiveness to filter time constant: FLW_TGT_RS 0.1 (PX4's default) -> 0.5 s.
FILTER_TAU_PER_RS = 5.0
# Below this target speed its course stays as it was (PX4's MINIMUM_SPEED_FOR_HEADING_CHANGE).
MIN_SPEED_FOR_COURSE = 0.1
# Nearer than this horizontally the heading is kept rather than turned to face the target.
MIN_DIST_FOR_YAW = 1.0
EST_VEL = 1 << 1     # FOLLOW_TARGET.est_capabilities: the velocity field is valid


class FollowTarget:
    def __init__(self, vehicle, wall_clock):
        self.v = vehicle
        self.wall = wall_clock
        # The last accepted target: world ENU position, ENU velocity (None: estimate it), times.
        self._pos: tuple[float, float, float] | None = None
        self._vel = (0.0, 0.0, 0.0)
        self._t_sim = -math.inf
        self._t_wall = -math.inf
        self._est: tuple[float, float, float] | None = None     # filtered target position
        self._course = NAN          # rad, NED heading of the target's motion
        self._offset_dir = NAN      # rad, NED bearing from the target to where the vehicle should be
        self.lost = True
        self.rejected = 0           # FOLLOW_TARGET messages with an unusable position
        self._last_reject_wall = -math.inf

    def handlers(self) -> dict:
        return {"FOLLOW_TARGET": self._on_follow_target}

    # -- the target on the wire ------------------------------------------------------------------
    def _on_follow_target(self, m) -> None:
        """A FOLLOW_TARGET from the ground station (taken in any mode, as PX4's target estimator runs
        always). A position outside -90..90 / -180..180 (MAVSDK's NaN latitude arrives as INT32_MIN)
        is refused with a warning, at most one a second; a NaN altitude keeps the last one."""
        v = self.v
        lat, lon = m.lat / 1e7, m.lon / 1e7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (m.lat == 0 and m.lon == 0):
            self.rejected += 1
            w = self.wall()
            if w - self._last_reject_wall >= 1.0:
                self._last_reject_wall = w
                v.statustext(WARNING, "Follow target: invalid target position ignored")
            return
        x, y, _ = v.geo.to_local(lat, lon, 0.0)
        if math.isfinite(m.alt):
            z = m.alt - v.geo.alt0_m
        else:
            z = self._pos[2] if self._pos is not None else v.terrain_at(x, y)
        t = v.t
        vel = None
        if m.est_capabilities & EST_VEL and all(math.isfinite(c) for c in m.vel):
            vel = (float(m.vel[1]), float(m.vel[0]), -float(m.vel[2]))     # NED -> ENU
        elif self._pos is not None and t - self._t_sim > 1e-3:
            dt = t - self._t_sim
            raw = ((x - self._pos[0]) / dt, (y - self._pos[1]) / dt, (z - self._pos[2]) / dt)
            # Blend with the last estimate, the more the less responsive (FLW_TGT_RS).
            k = min(1.0, max(0.05, 1.0 - self._rs()))
            vel = tuple(o + k * (r - o) for o, r in zip(self._vel, raw))
        self._vel = vel if vel is not None else (0.0, 0.0, 0.0)
        self._pos = (x, y, z)
        self._t_sim, self._t_wall = t, self.wall()

    def _rs(self) -> float:
        return min(1.0, max(0.0, self.v.params.get("FLW_TGT_RS", 0.1)))

    def fresh(self) -> bool:
        """A target heard from within TARGET_TIMEOUT_S on either clock."""
        return self._pos is not None and (self.v.t - self._t_sim <= TARGET_TIMEOUT_S
                                          or self.wall() - self._t_wall <= TARGET_TIMEOUT_S)

    def target(self) -> tuple[float, float, float] | None:
        """The filtered target position (world ENU), or None without a fresh target."""
        return self._est if not self.lost else None

    # -- the mode --------------------------------------------------------------------------------
    def enter(self) -> None:
        """Entering AUTO_FOLLOW_TARGET: filters start from the last target, the course anew."""
        self._est = self._predicted() if self.fresh() else None
        self._course = self._offset_dir = NAN
        self.lost = True

    def _predicted(self) -> tuple[float, float, float]:
        # Dead-reckon from the last message (capped at the timeout: a stale target does not run on).
        dt = min(max(0.0, self.v.t - self._t_sim), TARGET_TIMEOUT_S)
        return tuple(p + c * dt for p, c in zip(self._pos, self._vel))

    def update(self, dt: float) -> Setpoint | None:
        """This tick's setpoint in AUTO_FOLLOW_TARGET, or None while there is no target (hold)."""
        v = self.v
        if not self.fresh():
            if not self.lost:
                v.statustext(WARNING, "Follow target: target lost, holding")
            self.lost = True
            return None
        self.lost = False
        p = v.params
        pred = self._predicted()
        tau = FILTER_TAU_PER_RS * self._rs()
        if self._est is None or tau <= 0.0:
            self._est = pred
        else:
            k = min(1.0, dt / tau)
            self._est = tuple(e + k * (q - e) for e, q in zip(self._est, pred))
        tx, ty, tz = self._est
        vx, vy, vz = self._vel
        s = v.body.state
        fa = p.get("FLW_TGT_FA", 180.0)
        angle = math.radians(wrap_deg(fa) if math.isfinite(fa) else 180.0)    # PX4 wraps it: 480 -> 120
        if math.hypot(vx, vy) > MIN_SPEED_FOR_COURSE:
            self._course = math.atan2(vx, vy)
        elif self._course != self._course:
            # A target standing from the start: take the course that puts the vehicle where it is now.
            self._course = math.atan2(s.x - tx, s.y - ty) - angle
        want = wrap_rad(self._course + angle)
        dist = p.get("FLW_TGT_DST", 8.0)
        if self._offset_dir != self._offset_dir:
            self._offset_dir = want
        else:
            # Round the circle at no more than FLW_TGT_MAX_VEL (PX4's tangential limit on angle changes).
            step = p.get("FLW_TGT_MAX_VEL", 5.0) / max(dist, 1.0) * dt
            err = wrap_rad(want - self._offset_dir)
            self._offset_dir = wrap_rad(self._offset_dir + max(-step, min(step, err)))
        x = tx + dist * math.sin(self._offset_dir)
        y = ty + dist * math.cos(self._offset_dir)
        height = p.get("FLW_TGT_HT", 8.0)
        mode = int(p.get("FLW_TGT_ALT_M", 0))
        if mode == 1:
            z = v.terrain_at(x, y) + height
        elif mode == 2:
            z = tz + height
        else:
            z = v.home[2] + height
        x, y, z = v.fence_clamp(x, y, z)
        yaw = math.atan2(tx - s.x, ty - s.y) if math.hypot(tx - s.x, ty - s.y) > MIN_DIST_FOR_YAW else s.yaw
        if v.gimbal.roi is None and not v.gimbal.roi_next:
            v.gimbal.aim_at((s.x, s.y, s.z), (tx, ty, tz))    # PX4 points the gimbal at the target too
        return Setpoint(n=y, e=x, d=-z, vn=vy, ve=vx, vd=-vz if mode == 2 else 0.0, yaw=yaw)

