"""Navigator: turns the active mode into a trajectory setpoint (PX4's navigator + flight tasks).

In: the vehicle (state, home, parameters, mission, fence) and dt. Out: a :class:`Setpoint` in world NED
and the cruise speed for the position controller. Completion events (takeoff reached, landed at the end
of RTL, mission finished) are reported to the commander through ``vehicle.on_navigator_event``.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.angles import wrap_rad

from ..control import Setpoint
from . import flavour as F
from . import frames
from .mission import MISSION
from .roi import apply_roi, item_params

NAN = math.nan
# ArduCopter's GUIDED faces the target only while it is this far off (horizontally), then keeps its heading.
GUIDED_LOOK_AT_TARGET_M = 2.0

# MAV_CMD used in missions
NAV_WAYPOINT, NAV_LOITER_UNLIM = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME, NAV_RTL = mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND, NAV_TAKEOFF, NAV_DELAY = mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED, DO_SET_ROI = mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_DO_SET_ROI
DO_MOUNT_CONTROL, DO_GIMBAL_PITCHYAW = mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
# The region-of-interest commands, as mission items too (roi.py).
ROI_COMMANDS = (mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI_NONE, DO_SET_ROI,
                mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET)
NAV_LAST = mavlink.MAV_CMD_NAV_LAST   # ids up to it are navigation commands, the rest DO / CONDITION ones
# The orbit: PX4's radius range (FlightTaskOrbit's minimum, MC_ORBIT_RAD_MAX) and the radius and speed
# it starts with when entered without a DO_ORBIT; then this simulator's own choices, not PX4's values:
# the centripetal acceleration the speed is limited to and the gain that pulls it back onto the circle.
ORBIT_RADIUS_MIN_M, ORBIT_RADIUS_MAX_M = 1.0, 1000.0
ORBIT_DEFAULT_SPEED = 1.0
ORBIT_MAX_ACCEL = 3.0
ORBIT_RADIAL_GAIN = 1.0
# ORBIT_YAW_BEHAVIOUR
ORBIT_YAW_TO_CENTER = mavlink.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TO_CIRCLE_CENTER
ORBIT_YAW_INITIAL = mavlink.ORBIT_YAW_BEHAVIOUR_HOLD_INITIAL_HEADING
ORBIT_YAW_UNCONTROLLED = mavlink.ORBIT_YAW_BEHAVIOUR_UNCONTROLLED
ORBIT_YAW_TANGENT = mavlink.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE
ORBIT_YAW_RC_CONTROLLED = mavlink.ORBIT_YAW_BEHAVIOUR_RC_CONTROLLED


class Navigator:
    def __init__(self, vehicle):
        self.v = vehicle
        self.sp = Setpoint()
        self.speed = NAN                # requested cruise speed (DO_CHANGE_SPEED / reposition), NaN = default
        self.phase = ""
        self.rtl_alt = 0.0
        self.mission_index = 0
        self.mission_version = -1
        self.hold_until = NAN
        self.reached_sent = -1
        self.offboard = Setpoint()      # last external setpoint (offboard / guided), world NED
        self.finished = False
        # The orbit: centre (world ENU x, y), altitude z, signed radius (> 0 clockwise seen from above),
        # tangential speed, yaw behaviour and the heading held for ORBIT_YAW_INITIAL.
        self.orbit_center = (NAN, NAN)
        self.orbit_z = NAN
        self.orbit_radius = ORBIT_RADIUS_MIN_M
        self.orbit_speed = ORBIT_DEFAULT_SPEED
        self.orbit_yaw_mode = ORBIT_YAW_TO_CENTER
        self._orbit_heading = NAN
        # ArduCopter's GUIDED heading (its auto_yaw): a fixed one CONDITION_YAW set (NaN: none) and
        # its slew rate, or else the default behaviour, WP_YAW_BEHAVIOR's; the heading of travel the
        # default "look at the next waypoint" last took.
        self._guided_yaw_fixed = NAN
        self._guided_yaw_rate = NAN
        self._guided_yaw_cmd = NAN
        self._travel_yaw = NAN

    # -- helpers ---------------------------------------------------------------------------------
    def _pos(self):
        s = self.v.body.state
        return s.x, s.y, s.z

    def _stop_point(self):
        """Where the vehicle comes to rest braking at the controller's approach deceleration."""
        s = self.v.body.state
        sp = math.hypot(s.vx, s.vy)
        k = sp / (2.0 * 1.5) if sp > 0.1 else 0.0
        return s.x + s.vx * k, s.y + s.vy * k, s.z + max(-1.0, min(1.0, s.vz * 0.5))

    def _set_pos(self, x, y, z, yaw=NAN):
        x, y, z = self.v.fence_clamp(x, y, z)
        self.sp = Setpoint(n=y, e=x, d=-z, yaw=yaw)

    def hold_here(self, yaw=NAN):
        x, y, z = self._stop_point()
        self._set_pos(x, y, z, self.v.body.state.yaw if yaw != yaw else yaw)

    def cruise(self) -> float:
        p = self.v.params
        if self.v.flavour.name == "px4":
            default = p.get("MPC_XY_CRUISE", 5.0)
            vmax = p.get("MPC_XY_VEL_MAX", 5.0)
        else:
            default = vmax = p.get("WPNAV_SPEED", 500.0) / 100.0
        if self.v.commander.mode == F.OFFBOARD or self.v.commander.mode == F.GUIDED:
            return vmax
        return min(vmax, self.speed) if self.speed == self.speed and self.speed > 0 else min(vmax, default)

    # -- mode entry ------------------------------------------------------------------------------
    def enter(self, mode: str) -> None:
        v = self.v
        s = v.body.state
        self.phase = ""
        self.finished = False
        if mode != F.ORBIT:
            # An orbit lasts as long as the mode: entering ORBIT again without a DO_ORBIT starts afresh.
            self.orbit_center, self.orbit_z = (NAN, NAN), NAN
        if mode == F.TAKEOFF:
            alt = v.takeoff_alt_m
            if v.takeoff_override_m == v.takeoff_override_m:
                # A NAV_TAKEOFF altitude applies to that take-off only; MIS_TAKEOFF_ALT stays as set.
                alt = v.takeoff_override_m
                if v.commander.armed:
                    v.takeoff_override_m = math.nan
            self._set_pos(s.x, s.y, max(v.home[2], s.ground_z) + alt, s.yaw)
        elif mode == F.LAND:
            x, y, _ = self._stop_point()
            self.sp = Setpoint(n=y, e=x, yaw=s.yaw)
            self.phase = "descend"
        elif mode == F.RTL:
            self._enter_rtl()
        elif mode == F.MISSION:
            self._enter_mission()
        elif mode == F.ORBIT:
            if not math.isfinite(self.orbit_center[0] + self.orbit_z):
                # Entered as a mode, without a DO_ORBIT: PX4 circles at its minimum radius and speed
                # round a centre one radius north of where the vehicle is.
                self.set_orbit(ORBIT_RADIUS_MIN_M, ORBIT_DEFAULT_SPEED, ORBIT_YAW_TO_CENTER,
                               (s.x, s.y + ORBIT_RADIUS_MIN_M), s.z)
            self._orbit_heading = s.yaw
        elif mode == F.FOLLOW:
            v.follow.enter()
            self.hold_here()
            self.phase = "follow"
        elif mode in (F.OFFBOARD, F.GUIDED):
            o = self.offboard
            # ArduCopter's GUIDED starts from the stopping point: a target of an earlier flight is gone.
            unset = not (o.n == o.n or o.vn == o.vn or o.d == o.d or o.vd == o.vd or o.is_attitude)
            if mode == F.GUIDED or unset:
                self.hold_here()
                self.offboard = self.sp.copy()
            if mode == F.GUIDED:    # and its heading starts in the default yaw mode
                self._guided_yaw_fixed = self._guided_yaw_cmd = NAN
                self._travel_yaw = s.yaw
        else:   # HOLD and the manual-like modes
            self.hold_here()

    def _enter_rtl(self) -> None:
        v = self.v
        x, y, z = self._pos()
        hx, hy, hz = v.home
        p = v.params
        ret = p.get("RTL_RETURN_ALT", NAN)
        if ret != ret:
            ret = p.get("RTL_ALT", 3000.0) / 100.0
        # Clear the terrain on the way home by 10 m: the world is mountains, not PX4's flat field.
        peak = max(v.terrain_at(x + (hx - x) * k / 40.0, y + (hy - y) * k / 40.0) for k in range(41))
        self.rtl_alt = min(v.fence_hi[2] - 2.0, max(z, hz + ret, peak + 10.0))
        self.phase = "climb"
        self._set_pos(x, y, self.rtl_alt, v.body.state.yaw)

    def _enter_mission(self) -> None:
        v = self.v
        if self.mission_version != v.mission.version:
            self.mission_version = v.mission.version
            self.mission_index = v.mission.current
        self.phase = "start"
        self.reached_sent = -1
        self.hold_until = NAN
        self.hold_here()

    # -- per tick --------------------------------------------------------------------------------
    def update(self, dt: float, mode: str, t: float) -> Setpoint:
        v = self.v
        if mode == F.LAND:
            self._land_setpoint()
        elif mode == F.TAKEOFF:
            if not self.finished and v.body.state.z >= -self.sp.d - 0.5:
                self.finished = True
                v.on_navigator_event("takeoff_done")
        elif mode == F.RTL:
            self._rtl(t)
        elif mode == F.MISSION:
            self._mission(t)
        elif mode == F.ORBIT:
            self._orbit()
        elif mode == F.FOLLOW:
            self._follow(dt)
        elif mode == "POSCTL" and v.flavour.name == "px4":
            self._position_sticks(t)
        elif mode in (F.OFFBOARD, F.GUIDED):
            self.sp = self.offboard
            if mode == F.GUIDED and self.v.flavour.name == "ardupilot":
                self._guided_heading(dt)
            self._guided_takeoff_check()
        return self.sp

    # -- ArduCopter's GUIDED heading -------------------------------------------------------------
    def fix_guided_yaw(self, heading: float, rate: float = NAN) -> None:
        """CONDITION_YAW: hold ``heading`` (rad, NED), slewed at ``rate`` (rad/s; NaN: the yaw-rate
        limit), until a target without a heading puts the default yaw behaviour back."""
        self._guided_yaw_fixed = wrap_rad(heading)
        self._guided_yaw_rate = rate
        self._guided_yaw_cmd = self.v.controller.yaw_sp if rate == rate else NAN

    def _guided_heading(self, dt: float) -> None:
        """The GUIDED heading: CONDITION_YAW's since the last target, else the target's, else the default."""
        o = self.offboard
        if o.is_attitude:
            return
        if self._guided_yaw_fixed == self._guided_yaw_fixed:
            yaw = self._guided_yaw_fixed
            if self._guided_yaw_rate == self._guided_yaw_rate:
                cmd = self._guided_yaw_cmd if self._guided_yaw_cmd == self._guided_yaw_cmd else yaw
                err = wrap_rad(yaw - cmd)
                step = self._guided_yaw_rate * dt
                self._guided_yaw_cmd = yaw = wrap_rad(cmd + max(-step, min(step, err)))
        elif o.yaw == o.yaw or o.yaw_rate == o.yaw_rate:
            return                   # the target's own heading
        elif int(self.v.params.get("WP_YAW_BEHAVIOR", 2)) == 0:
            return                   # "never change yaw": the heading held
        else:
            # Look at the next waypoint: face the way to the target while it is some way off, and
            # keep that heading once there (the last heading of travel, not one set meanwhile).
            x, y, _ = self._pos()
            if o.n == o.n and o.e == o.e:
                if math.hypot(o.e - x, o.n - y) > GUIDED_LOOK_AT_TARGET_M:
                    self._travel_yaw = math.atan2(o.e - x, o.n - y)
            elif o.vn == o.vn and o.ve == o.ve and math.hypot(o.vn, o.ve) > 0.5:
                self._travel_yaw = math.atan2(o.ve, o.vn)     # a velocity target: along it
            yaw = self._travel_yaw
            if yaw != yaw:
                return
        sp = o.copy()
        sp.yaw = yaw
        self.sp = sp

    def _position_sticks(self, t: float) -> None:
        """PX4's position mode on MANUAL_CONTROL sticks: horizontal speed along the heading frame up to
        MPC_VEL_MANUAL, climb or sink up to the vertical limits, yaw rate up to MPC_MAN_Y_MAX; an axis
        whose stick is inside MPC_HOLD_DZ holds (position, altitude, heading where it is when let go).
        Without sticks for COM_RC_LOSS_T it holds where it is."""
        v = self.v
        s, p, sp = v.body.state, v.params, self.sp
        sticks = v.sticks if t - v.sticks_t <= p.get("COM_RC_LOSS_T", 0.5) else None
        if sticks is None:
            if self.phase != "sticks_lost":
                self.phase = "sticks_lost"
                self.hold_here()
            return
        self.phase = "sticks"
        pitch, roll, throttle, yaw = sticks
        dz = p.get("MPC_HOLD_DZ", 0.1)
        n, e, d, vn, ve, vd = sp.n, sp.e, sp.d, NAN, NAN, NAN
        if abs(pitch) > dz or abs(roll) > dz:
            vmax = p.get("MPC_VEL_MANUAL", 10.0)
            fwd, right = pitch * vmax, roll * vmax
            cy, sy = math.cos(s.yaw), math.sin(s.yaw)
            n = e = NAN
            vn, ve = fwd * cy - right * sy, fwd * sy + right * cy
        elif n != n or e != e:
            x, y, _ = self._stop_point()        # let go: brake and hold there
            n, e = y, x
        if abs(throttle) > dz:
            d = NAN
            vd = -throttle * (p.get("MPC_Z_VEL_MAX_UP", 3.0) if throttle > 0 else p.get("MPC_Z_VEL_MAX_DN", 1.5))
        elif d != d:
            d = -s.z
        if abs(yaw) > dz:
            yaw_sp, yaw_rate = NAN, math.radians(yaw * p.get("MPC_MAN_Y_MAX", 150.0))
        else:
            yaw_sp = sp.yaw if sp.yaw == sp.yaw else s.yaw
            yaw_rate = NAN
        self.sp = Setpoint(n=n, e=e, d=d, vn=vn, ve=ve, vd=vd, yaw=yaw_sp, yaw_rate=yaw_rate)

    def set_orbit(self, radius: float, speed: float, yaw_mode: int, center: tuple[float, float], z: float) -> None:
        """The orbit to fly in ORBIT mode (MAV_CMD_DO_ORBIT's parameters, checked by the caller)."""
        self.orbit_radius, self.orbit_speed, self.orbit_yaw_mode = radius, speed, yaw_mode
        self.orbit_center, self.orbit_z = center, z

    def _orbit(self) -> None:
        """Fly the circle: a horizontal velocity along it (plus a pull back onto it from wherever the
        vehicle is, the centre included) at the orbit's altitude, the heading by its yaw behaviour."""
        v = self.v
        s = v.body.state
        cx, cy = self.orbit_center
        r = abs(self.orbit_radius)
        dx, dy = s.x - cx, s.y - cy
        dist = math.hypot(dx, dy)
        ux, uy = (dx / dist, dy / dist) if dist > 0.1 else (0.0, 1.0)
        # Clockwise seen from above (ENU) for a positive radius.
        tx, ty = (uy, -ux) if self.orbit_radius > 0 else (-uy, ux)
        speed = min(abs(self.orbit_speed), self.cruise(), math.sqrt(ORBIT_MAX_ACCEL * r))
        # Towards the circle no faster than along it (at least 1 m/s), so that coming from the centre
        # it arrives without overshooting.
        reach = max(speed, 1.0)
        pull = max(-reach, min(reach, ORBIT_RADIAL_GAIN * (r - dist)))
        ve, vn = speed * tx + pull * ux, speed * ty + pull * uy
        mode = self.orbit_yaw_mode
        if mode == ORBIT_YAW_TO_CENTER:
            yaw = math.atan2(-dx, -dy) if dist > 0.5 else s.yaw
        elif mode == ORBIT_YAW_TANGENT:
            yaw = math.atan2(tx, ty)
        elif mode == ORBIT_YAW_INITIAL:
            yaw = self._orbit_heading
        else:   # ORBIT_YAW_UNCONTROLLED, and ORBIT_YAW_RC_CONTROLLED (there is no RC)
            yaw = NAN
        _, _, z = v.fence_clamp(cx, cy, self.orbit_z)
        self.sp = Setpoint(vn=vn, ve=ve, d=-z, yaw=yaw)

    def _follow(self, dt: float) -> None:
        """AUTO_FOLLOW_TARGET (follow.py); without a target, hold where the target was lost."""
        sp = self.v.follow.update(dt)
        if sp is not None:
            self.sp = sp
            self.phase = "follow"
        elif self.phase != "follow_hold":
            self.phase = "follow_hold"
            self.hold_here()

    def target_point(self) -> tuple[float, float, float] | None:
        """Where the vehicle is flying to now (world ENU; PX4's current position setpoint), for the
        gimbal's ROI_WPNEXT; None while the setpoint has no horizontal position."""
        sp = self.sp
        if sp.n != sp.n or sp.e != sp.e:
            return None
        return sp.e, sp.n, -sp.d if sp.d == sp.d else self.v.body.state.z

    def _guided_takeoff_check(self) -> None:
        v = self.v
        if self.phase == "guided_takeoff" and v.body.state.z >= -self.sp.d - 0.3:
            self.phase = ""
            v.on_navigator_event("takeoff_done")

    def _land_setpoint(self) -> None:
        v = self.v
        s = v.body.state
        p = v.params
        agl = v.body.height_above_ground
        if v.flavour.name == "px4":
            land_v, fast = p.get("MPC_LAND_SPEED", 0.7), p.get("MPC_Z_VEL_MAX_DN", 1.5)
            alt1, alt2 = p.get("MPC_LAND_ALT1", 10.0), p.get("MPC_LAND_ALT2", 5.0)
        else:
            land_v, fast = p.get("LAND_SPEED", 70.0) / 100.0, p.get("WPNAV_SPEED_DN", 150.0) / 100.0
            alt1, alt2 = 10.0, 10.0
        if agl > alt1:
            vd = fast
        elif agl > alt2 and alt1 > alt2:
            vd = land_v + (fast - land_v) * (agl - alt2) / (alt1 - alt2)
        else:
            vd = land_v
        self.sp = Setpoint(n=self.sp.n, e=self.sp.e, vd=vd, yaw=self.sp.yaw if self.sp.yaw == self.sp.yaw else s.yaw)

    def _rtl(self, t: float) -> None:
        v = self.v
        x, y, z = self._pos()
        hx, hy, hz = v.home
        if self.phase == "climb":
            if z >= self.rtl_alt - 1.0:
                self.phase = "return"
                yaw = math.atan2(hx - x, hy - y) if math.hypot(hx - x, hy - y) > 5.0 else v.body.state.yaw
                self._set_pos(hx, hy, self.rtl_alt, yaw)
        elif self.phase == "return":
            if math.hypot(hx - x, hy - y) < 1.0:
                p = v.params
                desc = p.get("RTL_DESCEND_ALT", NAN)
                desc = p.get("RTL_ALT_FINAL", 0.0) / 100.0 if desc != desc else desc
                self.phase = "descend"
                self._set_pos(hx, hy, min(self.rtl_alt, hz + max(desc, 2.0)), v.body.state.yaw)
        elif self.phase == "descend":
            if z <= -self.sp.d + 0.5:
                delay = v.params.get("RTL_LAND_DELAY", 0.0)
                if delay != delay:
                    delay = v.params.get("RTL_LOIT_TIME", 0.0) / 1000.0
                self.hold_until = t + max(0.0, delay) if delay >= 0 else math.inf
                self.phase = "loiter"
        elif self.phase == "loiter":
            if t >= self.hold_until:
                self.phase = "land"
                self.sp = Setpoint(n=hy, e=hx, yaw=v.body.state.yaw)
        elif self.phase == "land":
            self._land_setpoint()

    # -- missions --------------------------------------------------------------------------------
    def item_position(self, it: dict):
        """World ENU target of a mission item, or None when it has no position."""
        v = self.v
        frame = it["frame"]
        x0, y0, _ = self._pos()
        lat, lon = it["x"] / 1e7, it["y"] / 1e7
        if it["x"] == 0 and it["y"] == 0:
            x, y = x0, y0
        else:
            x, y, _ = v.geo.to_local(lat, lon, 0.0)
        alt = it["z"]
        if not math.isfinite(alt):
            z = self._pos()[2]
        elif frame in frames.AMSL:
            z = alt - v.geo.alt0_m
        elif frame in frames.TERRAIN_ALT:
            z = v.terrain_at(x, y) + alt
        else:
            z = v.home[2] + alt
        return x, y, z

    def _mission(self, t: float) -> None:
        v = self.v
        items = v.mission.items(MISSION)
        if self.mission_version != v.mission.version:
            # A new upload replaces the running mission: start it from its first item.
            self.mission_version = v.mission.version
            self.mission_index = 0
            self.phase = "start"
        if self.phase == "done":
            return
        if self.mission_index >= len(items):
            self.phase = "done"
            self.hold_here()
            v.on_navigator_event("mission_done")
            return
        it = items[self.mission_index]
        cmd = it["command"]
        x, y, z = self._pos()
        if self.phase == "start":
            self.phase = "run"
            self.hold_until = NAN
            v.mission.current = self.mission_index
            v.send_mission_current()
            if cmd in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_LAND):
                tx, ty, tz = self.item_position(it)
                if cmd == NAV_TAKEOFF:
                    tx, ty = x, y
                    tz = max(tz, v.home[2] + 1.0)
                if cmd == NAV_LAND:
                    self._set_pos(tx, ty, z, v.body.state.yaw)
                    self.phase = "land_approach"
                    return
                if v.commander.landed and cmd != NAV_TAKEOFF:
                    # PX4 inserts a vertical take-off before flying to the first waypoint.
                    self._set_pos(x, y, max(tz, v.home[2] + v.takeoff_alt_m), v.body.state.yaw)
                    self.phase = "auto_takeoff"
                    self._pending = (tx, ty, tz)
                    return
                yaw = it["param4"]
                if yaw == yaw:
                    yaw = math.radians(yaw)
                elif math.hypot(tx - x, ty - y) > 3.0:
                    yaw = math.atan2(tx - x, ty - y)
                else:
                    yaw = v.body.state.yaw
                self._set_pos(tx, ty, tz, yaw)
            elif cmd == NAV_RTL:
                # The mission hands over to RTL and is done with this item (PX4 reports no
                # MISSION_ITEM_REACHED for it), so with it as its last item the mission is finished.
                self._advance()
                v.on_navigator_event("mission_rtl")
                return
            elif cmd == DO_CHANGE_SPEED:
                if it["param2"] > 0:
                    self.speed = it["param2"]
                self._completed(cmd)
                return
            elif cmd in ROI_COMMANDS:
                apply_roi(v, cmd, item_params(it), it["frame"])
                self._completed(cmd)
                return
            elif cmd in (DO_GIMBAL_PITCHYAW, DO_MOUNT_CONTROL):
                if cmd == DO_GIMBAL_PITCHYAW:
                    # param5 travels in x: the manager flags
                    lock = bool(int(it["x"]) & mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK)
                    v.gimbal.command_angles(it["param1"], it["param2"], lock)
                else:
                    v.gimbal.command_angles(it["param1"], it["param3"], False)
                self._completed(cmd)
                return
            elif cmd == NAV_DELAY:
                self.hold_until = t + max(0.0, it["param1"])
                self.hold_here()
                self.phase = "wait"
                return
            else:   # items the simulator cannot act on are skipped, as PX4 skips unknown DO commands
                self._completed(cmd)
                return
        if self.phase == "auto_takeoff":
            if z >= -self.sp.d - 0.5:
                tx, ty, tz = self._pending
                yaw = math.atan2(tx - x, ty - y) if math.hypot(tx - x, ty - y) > 3.0 else v.body.state.yaw
                self._set_pos(tx, ty, tz, yaw)
                self.phase = "run"
            return
        if self.phase == "wait":
            if t >= self.hold_until:
                self._completed(cmd)
            return
        if self.phase == "land_approach":
            if math.hypot(-self.sp.e + x, -self.sp.n + y) < 1.0:
                v.on_navigator_event("mission_land")
            return
        if self.phase == "run":
            tx, ty, tz = self.sp.e, self.sp.n, -self.sp.d
            acc = it["param2"] if cmd == NAV_WAYPOINT and it["param2"] > 0 else v.params.get("NAV_ACC_RAD", 2.0)
            if cmd == NAV_TAKEOFF:
                reached = z >= tz - 0.5
            else:
                reached = math.hypot(tx - x, ty - y) < acc and abs(tz - z) < max(1.0, acc / 2)
            if reached:
                if cmd == NAV_LOITER_UNLIM:
                    self._report_reached()
                    self.phase = "loiter_forever"
                    return
                hold = it["param1"] if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
                if hold > 0:
                    # Reached once the hold is over, as both autopilots verify a waypoint with a hold.
                    self.hold_until = t + hold
                    self.phase = "wait"
                else:
                    self._completed(cmd)

    def mission_finished(self) -> bool:
        """The uploaded mission has run past its last item (a NAV_RTL that handed over included), until
        an upload or a new current item starts it again: PX4's mission_result.finished, which stays
        set in whatever mode follows (MISSION_CURRENT says COMPLETE; MAVSDK's mission plugin reads it)."""
        n = len(self.v.mission.items(MISSION))
        return n > 0 and self.mission_version == self.v.mission.version and self.mission_index >= n

    def _completed(self, cmd: int) -> None:
        """The current mission item (command ``cmd``) is done: MISSION_ITEM_REACHED for it (a DO
        command's only where the flavour reports those), then the next item."""
        if cmd <= NAV_LAST or self.v.flavour.reports_every_item_reached:
            self._report_reached()
        self._advance()

    def _report_reached(self) -> None:
        if self.reached_sent != self.mission_index:
            self.reached_sent = self.mission_index
            self.v.send_mission_reached(self.mission_index)

    def _advance(self) -> None:
        self.mission_index += 1
        self.phase = "start"
        self.v.mission.current = self.mission_index

    def set_offboard(self, sp: Setpoint) -> None:
        if self.v.flavour.name == "ardupilot":
            # ArduCopter: every target sets the yaw mode, to its own heading or, without yaw or yaw
            # rate, back to the default (auto_yaw.set_mode_to_default): either undoes a CONDITION_YAW.
            self._guided_yaw_fixed = self._guided_yaw_cmd = NAN
        self.offboard = sp

    def reposition(self, x: float, y: float, z: float, yaw: float, speed: float) -> None:
        if speed == speed and speed > 0:
            self.speed = speed
        self._set_pos(x, y, z, yaw if yaw == yaw else self.v.body.state.yaw)
        self.phase = "reposition"

    def guided_takeoff(self, alt_rel: float) -> None:
        s = self.v.body.state
        x, y, z = self.v.fence_clamp(s.x, s.y, max(self.v.home[2], s.ground_z) + alt_rel)
        self.offboard = Setpoint(n=y, e=x, d=-z, yaw=s.yaw)
        self.sp = self.offboard
        self.phase = "guided_takeoff"
