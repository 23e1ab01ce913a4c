"""MAV_FRAME groups, as the autopilot reads a position's frame: which frames put lat/lon in x/y, and
what their altitude is measured from (sea level, home, the terrain below).

Commands, setpoints and mission items share them; every group is a tuple of pymavlink's constants.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# x/y are latitude/longitude: degrees in the float forms, degE7 in the _INT forms (and in COMMAND_INT).
GLOBAL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
          mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
          mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
# The global frames whose MISSION_ITEM (float) x/y are degrees, not degE7.
GLOBAL_FLOAT = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT)
# Altitude above mean sea level, above home, above the terrain under the point.
AMSL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
RELATIVE_ALT = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
TERRAIN_ALT = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
