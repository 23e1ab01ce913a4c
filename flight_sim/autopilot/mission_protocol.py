"""The MAVLink mission micro-protocol on the vehicle's side, as PX4's mavlink mission manager: upload
(MISSION_COUNT, then a MISSION_REQUEST_INT per item, MISSION_ACK), download (MISSION_REQUEST_LIST,
MISSION_COUNT, MISSION_ITEM_INT per request), MISSION_CLEAR_ALL and MISSION_SET_CURRENT, for the
mission, fence and rally lists; the legacy float MISSION_ITEM / MISSION_REQUEST too. ArduPilot flavour:
a lone MISSION_ITEM(_INT) with current = 2 is a guided waypoint.

The lists and an upload's state are mission.py's. Uploads retry and time out on the wall clock: they
guard the link, not the vehicle.
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..control import Setpoint
from . import flavour as F
from . import frames
from . import mission as M

# An item request unanswered this long (wall seconds) is sent again; after this many, the upload is cancelled.
REQUEST_TIMEOUT_S = 0.5
MAX_RETRIES = 5
# MISSION_ITEM(_INT).current = 2: ArduPilot's "guided mode waypoint", a target outside any upload.
GUIDED_ITEM = 2


class MissionProtocol:
    def __init__(self, ep):
        self.ep = ep
        self.v = ep.v
        self.mav = ep.mav

    def handlers(self) -> dict:
        return {
            "MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request, "MISSION_ACK": self._on_ack, "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
        }

    def _ack(self, m, result: int, mission_type: int) -> None:
        self.mav.mission_ack_send(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(),
                                  type=result, mission_type=mission_type)

    # -- upload ----------------------------------------------------------------------------------
    def _on_count(self, m) -> None:
        mt = getattr(m, "mission_type", M.MISSION)
        if mt not in M.TYPES:
            self._ack(m, M.UNSUPPORTED, mt)
            return
        if m.count > M.MAX_ITEMS:
            self._ack(m, M.NO_SPACE, mt)
            return
        if m.count == 0:
            self.v.mission.clear(mt)
            self._ack(m, M.ACCEPTED, mt)
            return
        up = M.Upload(mt, m.count, (m.get_srcSystem(), m.get_srcComponent()))
        self.v.mission.upload = up
        self._request_item(up, 0)

    def _request_item(self, up: M.Upload, seq: int) -> None:
        up.last_request_wall = time.monotonic()
        if up.use_int:
            self.mav.mission_request_int_send(target_system=up.peer[0], target_component=up.peer[1], seq=seq,
                                              mission_type=up.mission_type)
        else:
            self.mav.mission_request_send(target_system=up.peer[0], target_component=up.peer[1], seq=seq,
                                          mission_type=up.mission_type)

    def _on_item(self, m) -> None:
        up = self.v.mission.upload
        mt = getattr(m, "mission_type", M.MISSION)
        if m.current == GUIDED_ITEM and mt == M.MISSION and self.v.flavour.name == "ardupilot":
            self._guided_item(m)
            return
        if up is None or mt != up.mission_type:
            return
        use_int = m.get_type() == "MISSION_ITEM_INT"
        if m.seq != len(up.items):
            # A repeat of an item already taken: ask for the one wanted, as PX4 does.
            if m.seq < len(up.items):
                self._request_item(up, len(up.items))
            else:
                self._ack(m, M.INVALID_SEQUENCE, mt)
            return
        item = M.item_from_msg(m, use_int)
        res = M.validate_item(item)
        if res != M.ACCEPTED:
            self.v.mission.upload = None
            self._ack(m, res, mt)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            up.use_int = use_int or up.use_int
            self._request_item(up, len(up.items))
        else:
            self.v.mission.commit(mt, up.items)
            self.v.mission.upload = None
            self._ack(m, M.ACCEPTED, mt)

    def _guided_item(self, m) -> None:
        """ArduPilot's guided waypoint: a lone MISSION_ITEM(_INT) with current = 2, outside any upload, is
        where to fly now in GUIDED (MAVProxy's `guided LAT LON ALT`, QGroundControl's "go to location");
        answered with a MISSION_ACK, ERROR outside GUIDED."""
        v = self.v
        item = M.item_from_msg(m, m.get_type() == "MISSION_ITEM_INT")
        if (M.validate_item(item) != M.ACCEPTED or item["command"] != mavlink.MAV_CMD_NAV_WAYPOINT
                or v.commander.mode != F.GUIDED):
            self._ack(m, M.ERROR, M.MISSION)
            return
        x, y, z = v.navigator.item_position(item)
        if not v.inside_fence(x, y, z):
            self._ack(m, M.ERROR, M.MISSION)
            return
        v.navigator.set_offboard(Setpoint(n=y, e=x, d=-z, yaw=math.nan))
        self._ack(m, M.ACCEPTED, M.MISSION)

    def check_upload_timeout(self) -> None:
        up = self.v.mission.upload
        if up is None:
            return
        if time.monotonic() - up.last_request_wall > REQUEST_TIMEOUT_S:
            up.retries += 1
            if up.retries > MAX_RETRIES:
                self.v.mission.upload = None
                self.mav.mission_ack_send(target_system=up.peer[0], target_component=up.peer[1],
                                          type=M.OPERATION_CANCELLED, mission_type=up.mission_type)
            else:
                self._request_item(up, len(up.items))

    # -- download --------------------------------------------------------------------------------
    def _on_request_list(self, m) -> None:
        mt = getattr(m, "mission_type", M.MISSION)
        if mt not in M.TYPES:
            self._ack(m, M.UNSUPPORTED, mt)
            return
        self.mav.mission_count_send(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(),
                                    count=len(self.v.mission.items(mt)), mission_type=mt)

    def _on_request(self, m) -> None:
        mt = getattr(m, "mission_type", M.MISSION)
        items = self.v.mission.items(mt)
        if not 0 <= m.seq < len(items):
            self._ack(m, M.INVALID_SEQUENCE, mt)
            return
        it = items[m.seq]
        current = 1 if (mt == M.MISSION and m.seq == self.v.mission.current) else 0
        common = dict(target_system=m.get_srcSystem(), target_component=m.get_srcComponent(), seq=it["seq"],
                      frame=it["frame"], command=it["command"], current=current, autocontinue=it["autocontinue"],
                      param1=it["param1"], param2=it["param2"], param3=it["param3"], param4=it["param4"],
                      z=it["z"], mission_type=mt)
        if m.get_type() == "MISSION_REQUEST_INT":
            self.mav.mission_item_int_send(x=it["x"], y=it["y"], **common)
        else:
            glob = it["frame"] in frames.GLOBAL_FLOAT
            self.mav.mission_item_send(x=it["x"] / 1e7 if glob else float(it["x"]),
                                       y=it["y"] / 1e7 if glob else float(it["y"]), **common)

    def _on_ack(self, m) -> None:
        pass   # the end of a download; nothing to do

    # -- the lists -------------------------------------------------------------------------------
    def _on_clear(self, m) -> None:
        mt = getattr(m, "mission_type", M.MISSION)
        if mt == M.ALL:
            for k in M.TYPES:
                self.v.mission.clear(k)
        elif mt in M.TYPES:
            self.v.mission.clear(mt)
        else:
            self._ack(m, M.UNSUPPORTED, mt)
            return
        self._ack(m, M.ACCEPTED, mt)

    def _on_set_current(self, m) -> None:
        if 0 <= m.seq < len(self.v.mission.items(M.MISSION)):
            self.make_current(m.seq)
        self.ep.telemetry.send_mission_current()

    def make_current(self, seq: int) -> None:
        """Item ``seq`` is the mission's current one: a running mission flies on from it."""
        v = self.v
        v.mission.current = seq
        v.navigator.mission_index = seq
        v.navigator.phase = "start"
