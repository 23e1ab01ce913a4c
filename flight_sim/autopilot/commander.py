"""Commander: arming with pre-arm checks, mode transitions with PX4's rules, the land detector and
the failsafes (offboard loss, battery, geofence, crash).

Vehicle behaviour runs on the simulated clock ``t``; the offboard-stream guard watches the link and
runs on the wall clock (docs/design.md#lockstep-traps: at 50x a 20 Hz wall-clock stream is 0.4 Hz of simulated time).
"""

from __future__ import annotations

import collections
import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import flavour as F

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED, UNSUPPORTED, FAILED = mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED
# MAV_LANDED_STATE
ON_GROUND, IN_AIR = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR
TAKING_OFF, LANDING = mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING

# MAV_SEVERITY
EMERGENCY, ALERT, CRITICAL = mavlink.MAV_SEVERITY_EMERGENCY, mavlink.MAV_SEVERITY_ALERT, mavlink.MAV_SEVERITY_CRITICAL
ERROR, WARNING, NOTICE = mavlink.MAV_SEVERITY_ERROR, mavlink.MAV_SEVERITY_WARNING, mavlink.MAV_SEVERITY_NOTICE
INFO = mavlink.MAV_SEVERITY_INFO

GPS_WARMUP_S = 1.0   # simulated seconds before the estimator reports a position (and home is set)


class Commander:
    def __init__(self, vehicle, wall_clock=time.monotonic):
        self.v = vehicle
        self.wall = wall_clock
        self.armed = False
        self.mode = F.HOLD
        self.crashed = False
        self.terminated = False
        self.landed = True
        self.landed_state = ON_GROUND
        self.failsafe = ""
        self.battery_warned = 0          # 0 none, 1 low, 2 critical, 3 emergency
        self.armed_at = 0.0
        self.touchdown_since = math.nan
        self.landed_since = math.nan
        self.failsafe_hold_since = math.nan
        self.gps_ok = False
        self._gps_failed = False    # an injected GPS failure (failures.py)
        self._had_fix = False
        self._setpoint_walls: collections.deque[float] = collections.deque(maxlen=8)
        self._setpoint_sim = -math.inf

    # -- link-side facts (wall clock) -------------------------------------------------------------
    def note_offboard_setpoint(self) -> None:
        self._setpoint_walls.append(self.wall())
        self._setpoint_sim = self.v.t

    def offboard_stream_ok(self) -> bool:
        """PX4's "offboard signal available": a setpoint arrived within COM_OF_LOSS_T. A single fresh
        setpoint is enough to switch (MAVSDK's set-then-start relies on it); the stream must then keep
        coming faster than the timeout. The signal counts as lost only when the timeout has passed on
        both clocks: on the wall clock alone, a lockstep pause (the master waiting for a slow agent)
        would fail a vehicle that has not moved in simulated time; on the simulated clock alone, a
        20 Hz wall-clock stream at 50x speed would look like 0.4 Hz."""
        if not self._setpoint_walls:
            return False
        loss = max(self.v.params.get("COM_OF_LOSS_T", 1.0), 0.1)
        return self.wall() - self._setpoint_walls[-1] <= loss or self.v.t - self._setpoint_sim <= loss

    # -- checks ----------------------------------------------------------------------------------
    def prearm_failure(self) -> str:
        v = self.v
        if self.crashed:
            return "Crash detected: vehicle must be recovered"
        if not self.gps_ok:
            return "Preflight Fail: No valid position estimate"
        if v.battery.remaining <= v.battery_emergency_thr():
            return "Preflight Fail: Battery critically low"
        if not v.inside_fence(*v.position()):
            return "Preflight Fail: Vehicle outside geofence"
        if self.mode == F.OFFBOARD and not self.offboard_stream_ok():
            return "Preflight Fail: Offboard signal lost"
        if v.flavour.name == "ardupilot" and self.mode in (F.RTL, F.LAND):
            return "Arm: Mode not armable"
        return ""

    # -- arming ----------------------------------------------------------------------------------
    def arm(self, t: float, force: bool) -> int:
        if self.armed:
            return ACCEPTED
        if self.crashed or self.terminated:
            self.v.statustext(CRITICAL, "Arming denied: crash detected" if self.crashed else
                              "Arming denied: flight termination active")
            return DENIED
        why = "" if force else self.prearm_failure()
        if why:
            self.v.statustext(CRITICAL, why)
            return DENIED if self.v.flavour.name == "px4" else FAILED
        if not self.landed and not force:
            return DENIED
        self.armed = True
        self.armed_at = t
        self.landed_since = t
        self.v.on_armed(t)
        self.v.statustext(INFO, "Armed by external command")
        return ACCEPTED

    def disarm(self, t: float, force: bool, reason: str = "external command") -> int:
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self.v.statustext(CRITICAL, "Disarming denied: not landed")
            return DENIED
        self.armed = False
        self.v.statustext(INFO, f"Disarmed by {reason}")
        if self.mode in (F.LAND, F.RTL, F.TAKEOFF, F.MISSION) and self.v.flavour.name == "px4":
            self.set_mode(F.HOLD, t, internal=True)
        return ACCEPTED

    # -- modes -----------------------------------------------------------------------------------
    def set_mode(self, mode: str, t: float, internal: bool = False) -> int:
        v = self.v
        if self.crashed and mode != self.mode:
            return DENIED
        if not internal:
            if mode == F.OFFBOARD and not self.offboard_stream_ok():
                v.statustext(CRITICAL, "Switching to Offboard is currently not available")
                return TEMPORARILY_REJECTED
            if mode in (F.ORBIT, F.FOLLOW) and (self.landed or not self.armed):
                what = "Orbit" if mode == F.ORBIT else "Follow target"
                v.statustext(CRITICAL, f"{what}: not available on the ground")
                return TEMPORARILY_REJECTED
            if mode in (F.RTL, F.MISSION, F.TAKEOFF, F.LAND, F.OFFBOARD, F.GUIDED, F.HOLD, F.ORBIT,
                        F.FOLLOW) and not self.gps_ok:
                v.statustext(CRITICAL, "No valid position estimate")
                return TEMPORARILY_REJECTED
            if mode == F.MISSION:
                why = v.mission_problem()
                if why:
                    v.statustext(CRITICAL, why)
                    return DENIED
        self.failsafe = "" if not internal else self.failsafe
        self.failsafe_hold_since = math.nan
        if mode == self.mode and mode not in (F.MISSION, F.TAKEOFF):
            return ACCEPTED
        self.mode = mode
        v.navigator.enter(mode)
        return ACCEPTED

    # -- per tick --------------------------------------------------------------------------------
    def update(self, dt: float, t: float) -> None:
        v = self.v
        if not self.gps_ok and t >= GPS_WARMUP_S and not self._gps_failed:
            self.gps_ok = True
            if not self._had_fix:
                self._had_fix = True
                v.on_gps_fix(t)
        if self.crashed:
            return
        self._land_detector(t)
        if not self.armed:
            return
        self._auto_disarm(t)
        # Offboard stream loss -> HOLD, then LAND if it does not come back (PX4 COM_OBL_RC_ACT hold,
        # followed by the land action once holding has lasted COM_OF_LOSS_T x 10).
        if self.mode == F.OFFBOARD and not self.offboard_stream_ok():
            v.statustext(CRITICAL, "Failsafe activated: offboard signal lost, holding")
            self.set_mode(F.HOLD, t, internal=True)
            self.failsafe = "offboard"
            self.failsafe_hold_since = t
        if self.failsafe == "offboard" and self.mode == F.HOLD and not self.landed:
            if t - self.failsafe_hold_since >= 10.0 * max(v.params.get("COM_OF_LOSS_T", 1.0), 0.5):
                v.statustext(CRITICAL, "Failsafe: offboard signal still lost, landing")
                self.set_mode(F.LAND, t, internal=True)
                self.failsafe = "offboard_land"
        self._battery(t)
        self._geofence(t)

    def _land_detector(self, t: float) -> None:
        v = self.v
        s = v.body.state
        agl = v.body.height_above_ground
        if self.landed:
            if self.armed and agl > 0.3:
                self.landed = False
                self.landed_since = math.nan
            self.landed_state = TAKING_OFF if (self.armed and v.wants_to_fly()) else ON_GROUND
            return
        # In the air: touched down when the feet are on the ground, the vehicle barely moves and the
        # controller is not holding it up (descending or at low thrust), for half a second.
        hover = v.hover_thrust_n()
        touching = s.on_ground and abs(s.vz) < 0.3 and math.hypot(s.vx, s.vy) < 0.5
        low = (self.mode == F.LAND or v.controller.thrust_n < 0.75 * hover or
               (v.navigator.phase == "land" and self.mode == F.RTL))
        if touching and low:
            if self.touchdown_since != self.touchdown_since:
                self.touchdown_since = t
            if t - self.touchdown_since >= 0.5:
                self.landed = True
                self.landed_since = t
                self.touchdown_since = math.nan
                v.on_landed(t)
        else:
            self.touchdown_since = math.nan
        descending = self.mode == F.LAND or (self.mode == F.RTL and v.navigator.phase == "land")
        self.landed_state = LANDING if descending else (TAKING_OFF if self.mode == F.TAKEOFF else IN_AIR)

    def _auto_disarm(self, t: float) -> None:
        v = self.v
        if not self.landed:
            return
        if v.flavour.name == "px4":
            after_land = v.params.get("COM_DISARM_LAND", 2.0)
            preflight = v.params.get("COM_DISARM_PRFLT", 10.0)
        else:
            after_land = preflight = v.params.get("DISARM_DELAY", 10)
        flown = getattr(v, "has_flown", False)
        limit = after_land if flown else preflight
        if limit > 0 and t - self.landed_since >= limit and not v.wants_to_fly():
            self.disarm(t, True, "auto disarm on land" if flown else "auto preflight disarming")

    def _battery(self, t: float) -> None:
        v = self.v
        rem = v.battery.remaining
        low, crit, emerg = v.battery_thresholds()
        level = 3 if rem <= emerg else 2 if rem <= crit else 1 if rem <= low else 0
        if level <= self.battery_warned:
            return
        self.battery_warned = level
        if level == 1:
            v.statustext(WARNING, "Low battery level, return advised")
        elif level == 2:
            v.statustext(CRITICAL, "Critical battery level, executing RTL")
            if not self.landed and self.mode not in (F.LAND, F.RTL):
                self.set_mode(F.RTL, t, internal=True)
                self.failsafe = "battery"
        elif level == 3:
            v.statustext(EMERGENCY, "Emergency battery level, landing")
            if not self.landed and self.mode != F.LAND:
                self.set_mode(F.LAND, t, internal=True)
                self.failsafe = "battery"

    def _geofence(self, t: float) -> None:
        """PX4-style predictive fence on the world box: hold inside it before the vehicle would cross."""
        v = self.v
        s = v.body.state
        if self.landed or self.mode in (F.LAND,):
            return
        look = 1.0
        px, py, pz = s.x + s.vx * look, s.y + s.vy * look, s.z + s.vz * look
        if v.inside_fence(px, py, pz, margin=0.5):
            return
        sp = v.navigator.sp
        tgt_in = sp.n == sp.n and v.inside_fence(sp.e, sp.n, -sp.d if sp.d == sp.d else s.z, margin=0.4)
        if self.mode in (F.HOLD,) and tgt_in:
            return   # already holding at a point inside the fence
        v.statustext(CRITICAL, "Geofence violation: holding")
        self.set_mode(F.HOLD, t, internal=True)
        self.failsafe = "geofence"

    def gps_failed(self, failed: bool, t: float) -> None:
        """The GPS went off (or came back): no position estimate; in the air PX4 lands where it is
        (its failsafe without a global position)."""
        self._gps_failed = failed
        if not failed:
            return
        self.gps_ok = False
        if self.armed and not self.landed and self.mode != F.LAND:
            self.v.statustext(CRITICAL, "Failsafe activated: no global position, landing")
            self.set_mode(F.LAND, t, internal=True)
            self.failsafe = "position"

    def terminate(self, t: float) -> None:
        """Flight termination: motors off for good; the vehicle falls and the crash detector takes over."""
        if self.terminated or self.crashed:
            return
        self.terminated = True
        self.armed = False
        self.v.statustext(EMERGENCY, "Flight termination active: motors stopped")

    def crash(self, t: float, why: str) -> None:
        if self.crashed:
            return
        self.crashed = True
        self.armed = False
        self.landed = True
        self.landed_state = ON_GROUND
        self.v.statustext(EMERGENCY, f"Crash detected: {why}. Motors stopped")
        self.v.on_crash(t)
