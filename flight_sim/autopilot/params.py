"""The parameter set of one vehicle, as PX4 (or ArduPilot) names and types them.

Values live as Python numbers; the wire encoding (PX4 packs INT32 bytewise into the float field,
ArduPilot casts) belongs to the flavour. Every parameter here is either used by the simulator
or is one that QGroundControl/MAVSDK expects to find at connect; none is decorative.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass
class ParamDef:
    name: str
    type: int
    default: float
    lo: float = -math.inf
    hi: float = math.inf


def px4_params(cfg) -> list[ParamDef]:
    """PX4 v1.14 names. ``cfg`` is the scenario Config (speeds and sensing come from it)."""
    ph, se = cfg.physical, cfg.sensing
    return [
        # Mission / navigator
        ParamDef("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 160.0),
        ParamDef("NAV_ACC_RAD", REAL32, 2.0, 0.05, 200.0),
        ParamDef("NAV_DLL_ACT", INT32, 0, 0, 6),
        ParamDef("NAV_RCL_ACT", INT32, 2, 0, 6),
        ParamDef("RTL_RETURN_ALT", REAL32, 30.0, 0.0, 160.0),
        ParamDef("RTL_DESCEND_ALT", REAL32, 10.0, 2.0, 160.0),
        ParamDef("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0),
        # Multicopter position control
        ParamDef("MPC_XY_CRUISE", REAL32, ph.speed_m_s, 0.1, 30.0),
        ParamDef("MPC_XY_VEL_MAX", REAL32, ph.speed_m_s, 0.1, 30.0),
        ParamDef("MPC_Z_VEL_MAX_UP", REAL32, ph.vertical_speed_m_s, 0.1, 10.0),
        ParamDef("MPC_Z_VEL_MAX_DN", REAL32, min(1.5, ph.vertical_speed_m_s), 0.1, 10.0),
        ParamDef("MPC_TKO_SPEED", REAL32, min(1.5, ph.vertical_speed_m_s), 0.1, 10.0),
        # Position mode from MANUAL_CONTROL sticks: full stick speed, yaw rate (deg/s), centre deadzone
        ParamDef("MPC_VEL_MANUAL", REAL32, min(10.0, ph.speed_m_s), 1.0, 20.0),
        ParamDef("MPC_MAN_Y_MAX", REAL32, 150.0, 0.0, 400.0),
        ParamDef("MPC_HOLD_DZ", REAL32, 0.1, 0.0, 1.0),
        ParamDef("MPC_LAND_SPEED", REAL32, 0.7, 0.1, 5.0),
        ParamDef("MPC_LAND_ALT1", REAL32, 10.0, 0.0, 122.0),
        ParamDef("MPC_LAND_ALT2", REAL32, 5.0, 0.0, 122.0),
        ParamDef("MPC_ACC_HOR", REAL32, 3.0, 0.5, 15.0),
        ParamDef("MPC_ACC_UP_MAX", REAL32, 3.0, 0.5, 15.0),
        ParamDef("MPC_TILTMAX_AIR", REAL32, 35.0, 20.0, 89.0),
        ParamDef("MPC_YAWRAUTO_MAX", REAL32, 60.0, 5.0, 360.0),
        ParamDef("MPC_THR_MIN", REAL32, 0.08, 0.05, 0.5),
        ParamDef("MPC_THR_MAX", REAL32, 0.95, 0.5, 1.0),
        ParamDef("MPC_XY_P", REAL32, 0.95, 0.0, 2.0),
        ParamDef("MPC_Z_P", REAL32, 1.0, 0.0, 1.5),
        ParamDef("MPC_XY_VEL_P_ACC", REAL32, 1.8, 1.2, 5.0),
        ParamDef("MPC_XY_VEL_I_ACC", REAL32, 0.4, 0.0, 60.0),
        ParamDef("MPC_Z_VEL_P_ACC", REAL32, 4.0, 2.0, 15.0),
        ParamDef("MPC_Z_VEL_I_ACC", REAL32, 2.0, 0.2, 3.0),
        ParamDef("MC_ROLL_P", REAL32, 6.5, 0.0, 12.0),
        ParamDef("MC_PITCH_P", REAL32, 6.5, 0.0, 12.0),
        ParamDef("MC_YAW_P", REAL32, 2.8, 0.0, 5.0),
        ParamDef("MC_ROLLRATE_MAX", REAL32, 220.0, 0.0, 1800.0),
        ParamDef("MC_PITCHRATE_MAX", REAL32, 220.0, 0.0, 1800.0),
        ParamDef("MC_YAWRATE_MAX", REAL32, 200.0, 0.0, 1800.0),
        # Commander
        ParamDef("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0),
        ParamDef("COM_OBL_RC_ACT", INT32, 0, -1, 7),
        ParamDef("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0),
        ParamDef("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0),
        # 3: RC or MAVLink MANUAL_CONTROL, whichever comes first (PX4's default; there is no RC here);
        # 0 (RC only) and 4 (stick input disabled) ignore MANUAL_CONTROL.
        ParamDef("COM_RC_IN_MODE", INT32, 3, 0, 4),
        ParamDef("COM_RC_LOSS_T", REAL32, 0.5, 0.0, 35.0),
        ParamDef("COM_ARM_WO_GPS", INT32, 0, 0, 1),
        ParamDef("COM_LOW_BAT_ACT", INT32, 3, 0, 3),
        ParamDef("COM_FLTMODE1", INT32, -1, -1, 20),
        # Battery
        ParamDef("BAT1_CAPACITY", REAL32, 5100.0, -1.0, 100000.0),
        ParamDef("BAT1_N_CELLS", INT32, 3, 1, 16),
        ParamDef("BAT1_V_CHARGED", REAL32, 4.2, 3.0, 5.0),
        ParamDef("BAT1_V_EMPTY", REAL32, 3.5, 2.5, 4.0),
        ParamDef("BAT_LOW_THR", REAL32, 0.15, 0.12, 0.5),
        ParamDef("BAT_CRIT_THR", REAL32, 0.07, 0.05, 0.5),
        ParamDef("BAT_EMERGEN_THR", REAL32, 0.05, 0.03, 0.5),
        # Geofence (a mission's world box, an uploaded fence; these add PX4's own limits)
        ParamDef("GF_ACTION", INT32, 2, 0, 5),
        ParamDef("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0),
        ParamDef("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0),
        # Follow target (AUTO_FOLLOW_TARGET, follow.py): PX4's FlightTaskAutoFollowTarget's names,
        # defaults and ranges; FLW_TGT_FA has no clamp here because PX4 wraps it (480 -> 120).
        ParamDef("FLW_TGT_HT", REAL32, 8.0, 8.0, 160.0),
        ParamDef("FLW_TGT_DST", REAL32, 8.0, 1.0, 500.0),
        ParamDef("FLW_TGT_FA", REAL32, 180.0),
        ParamDef("FLW_TGT_RS", REAL32, 0.1, 0.0, 1.0),
        ParamDef("FLW_TGT_ALT_M", INT32, 0, 0, 2),
        ParamDef("FLW_TGT_MAX_VEL", REAL32, 5.0, 0.0, 20.0),
        # Gimbal (mount) and sensing
        ParamDef("MNT_MODE_IN", INT32, 4, -1, 4),
        ParamDef("MNT_MODE_OUT", INT32, 2, 0, 2),
        ParamDef("MNT_RATE_PITCH", REAL32, 90.0, 1.0, 720.0),
        ParamDef("MNT_RATE_YAW", REAL32, 90.0, 1.0, 720.0),
        ParamDef("MNT_MAX_PITCH", REAL32, 0.0, -90.0, 90.0),
        ParamDef("MNT_MIN_PITCH", REAL32, -90.0, -90.0, 90.0),
        ParamDef("CP_DIST", REAL32, -1.0, -1.0, 50.0),
        ParamDef("SENS_EN_LIDAR", INT32, se.lidar_count, 0, 72),
        # Identity and the calibration/airframe ids QGroundControl checks at connect
        ParamDef("MAV_SYS_ID", INT32, 1, 1, 250),
        ParamDef("MAV_COMP_ID", INT32, 1, 1, 250),
        ParamDef("MAV_TYPE", INT32, 2, 0, 30),
        ParamDef("SYS_AUTOSTART", INT32, 4001, 0, 9999999),
        ParamDef("SYS_FAILURE_EN", INT32, 0, 0, 1),      # failure injection (failures.py)
        ParamDef("SYS_AUTOCONFIG", INT32, 0, 0, 2),
        ParamDef("SYS_HITL", INT32, 0, -1, 2),
        ParamDef("CAL_ACC0_ID", INT32, 1310988, -math.inf, math.inf),
        ParamDef("CAL_GYRO0_ID", INT32, 1310988, -math.inf, math.inf),
        ParamDef("CAL_MAG0_ID", INT32, 197388, -math.inf, math.inf),
        ParamDef("SENS_BOARD_ROT", INT32, 0, 0, 40),
        ParamDef("CBRK_SUPPLY_CHK", INT32, 894281, 0, 894281),
        ParamDef("CBRK_USB_CHK", INT32, 197848, 0, 197848),
        ParamDef("SDLOG_MODE", INT32, 0, -1, 4),
        ParamDef("RC_MAP_ROLL", INT32, 0, 0, 18),
        ParamDef("RC_MAP_PITCH", INT32, 0, 0, 18),
        ParamDef("RC_MAP_YAW", INT32, 0, 0, 18),
        ParamDef("RC_MAP_THROTTLE", INT32, 0, 0, 18),
    ]


def ardupilot_params(cfg) -> list[ParamDef]:
    """ArduPilot Copter 4.x names (those the simulator uses, and the basics MAVProxy shows)."""
    ph = cfg.physical
    return [
        ParamDef("WPNAV_SPEED", REAL32, ph.speed_m_s * 100.0, 10.0, 3000.0),       # cm/s
        ParamDef("WPNAV_SPEED_UP", REAL32, ph.vertical_speed_m_s * 100.0, 10.0, 1000.0),
        ParamDef("WPNAV_SPEED_DN", REAL32, min(150.0, ph.vertical_speed_m_s * 100.0), 10.0, 500.0),
        ParamDef("WPNAV_ACCEL", REAL32, 300.0, 50.0, 1000.0),
        ParamDef("WPNAV_RADIUS", REAL32, 200.0, 5.0, 1000.0),
        ParamDef("LAND_SPEED", REAL32, 70.0, 30.0, 200.0),
        ParamDef("ANGLE_MAX", REAL32, 3500.0, 1000.0, 8000.0),                      # centidegrees
        ParamDef("ATC_SLEW_YAW", REAL32, 6000.0, 500.0, 18000.0),
        # 0 never change yaw, 1 face the next waypoint, 2 the same except in RTL, 3 along the course:
        # the yaw mode a GUIDED target without a heading puts back (navigator._guided_heading)
        ParamDef("WP_YAW_BEHAVIOR", INT32, 2, 0, 3),
        ParamDef("RTL_ALT", REAL32, 3000.0, 200.0, 8000.0),                         # cm
        ParamDef("RTL_ALT_FINAL", REAL32, 0.0, 0.0, 1000.0),
        ParamDef("RTL_LOIT_TIME", REAL32, 0.0, 0.0, 60000.0),                       # ms
        ParamDef("DISARM_DELAY", INT32, 10, 0, 127),
        ParamDef("FS_GCS_ENABLE", INT32, 0, 0, 7),
        ParamDef("FS_BATT_ENABLE", INT32, 2, 0, 6),
        ParamDef("BATT_CAPACITY", INT32, 5100, 0, 100000),
        ParamDef("BATT_LOW_MAH", INT32, 765, 0, 100000),
        ParamDef("BATT_CRT_MAH", INT32, 357, 0, 100000),
        ParamDef("BATT_FS_LOW_ACT", INT32, 2, 0, 5),
        ParamDef("BATT_FS_CRT_ACT", INT32, 1, 0, 5),
        ParamDef("FENCE_ENABLE", INT32, 1, 0, 1),
        ParamDef("FENCE_ACTION", INT32, 4, 0, 5),
        ParamDef("MNT1_TYPE", INT32, 1, 0, 10),
        ParamDef("MNT1_PITCH_MIN", REAL32, -90.0, -90.0, 90.0),
        ParamDef("MNT1_PITCH_MAX", REAL32, 0.0, -90.0, 90.0),
        ParamDef("PRX1_TYPE", INT32, 2, 0, 20),
        ParamDef("SYSID_THISMAV", INT32, 1, 1, 255),
        ParamDef("FRAME_CLASS", INT32, 1, 0, 20),
        ParamDef("FRAME_TYPE", INT32, 1, 0, 20),
        ParamDef("SR0_POSITION", INT32, 0, 0, 50),
        ParamDef("SR0_EXTRA1", INT32, 0, 0, 50),
    ]


def encode_px4(type_: int, value: float) -> float:
    if type_ == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_px4(type_: int, wire: float) -> float:
    if type_ == INT32:
        return struct.unpack("<i", struct.pack("<f", wire))[0]
    return float(wire)


def encode_cast(type_: int, value: float) -> float:
    return float(value)


def decode_cast(type_: int, wire: float) -> float:
    if type_ == INT32:
        return int(round(wire)) if math.isfinite(wire) else math.nan
    return float(wire)


class ParamStore:
    """Name -> value with the definitions' types and bounds; ``on_change`` callbacks apply values."""

    def __init__(self, defs: list[ParamDef], overrides: dict[str, float] | None = None):
        self.defs = {d.name: d for d in sorted(defs, key=lambda d: d.name)}
        self.names = list(self.defs)   # PX4 sends the list sorted by name; index is position here
        self.index = {n: i for i, n in enumerate(self.names)}
        self.values = {d.name: d.default for d in self.defs.values()}
        self._listeners: list[Callable[[str, float], None]] = []
        for k, v in (overrides or {}).items():
            if k in self.values:
                self.values[k] = v

    def on_change(self, fn: Callable[[str, float], None]) -> None:
        self._listeners.append(fn)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get(self, name: str, default: float = math.nan) -> float:
        return self.values.get(name, default)

    def set(self, name: str, value: float) -> bool:
        """Set a parameter; False (nothing changes) for an unknown name or a non-finite value.
        Out-of-range values are clamped to the parameter's bounds, as PX4's param limits do in QGC."""
        d = self.defs.get(name)
        if d is None or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        value = max(d.lo, min(d.hi, value))
        if d.type == INT32:
            value = int(value)
        self.values[name] = value
        for fn in self._listeners:
            fn(name, value)
        return True
