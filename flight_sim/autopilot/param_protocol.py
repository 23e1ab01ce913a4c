"""The MAVLink parameter protocol on the vehicle's side: PARAM_REQUEST_LIST (the whole list, sent a
batch per poll), PARAM_REQUEST_READ, PARAM_SET, each answered with PARAM_VALUE.

The values, types and bounds are params.py's; how a value travels in PARAM_VALUE's float is the
flavour's (flavour.py).
"""

from __future__ import annotations

from .commander import WARNING

# PARAM_VALUEs per poll (20 ms of simulated time): a whole list in well under a second, without one
# poll flooding the link.
BATCH = 25


def _param_name(m) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0]


class ParamProtocol:
    def __init__(self, ep):
        self.v = ep.v
        self.mav = ep.mav
        self._queue: list[int] = []      # indices still to send for a PARAM_REQUEST_LIST

    def handlers(self) -> dict:
        return {"PARAM_REQUEST_LIST": self._on_list, "PARAM_REQUEST_READ": self._on_read,
                "PARAM_SET": self._on_set}

    def send_queued(self) -> None:
        """The next batch of a list being sent."""
        if self._queue:
            batch, self._queue = self._queue[:BATCH], self._queue[BATCH:]
            for i in batch:
                self.send_param(i)

    def send_param(self, index: int) -> None:
        ps = self.v.params
        if not 0 <= index < len(ps.names):
            return
        name = ps.names[index]
        d = ps.defs[name]
        self.mav.param_value_send(param_id=name.encode(),
                                  param_value=self.v.flavour.encode_param(d.type, ps.values[name]),
                                  param_type=d.type, param_count=len(ps.names), param_index=index)

    def _on_list(self, m) -> None:
        self._queue = list(range(len(self.v.params.names)))

    def _on_read(self, m) -> None:
        ps = self.v.params
        if m.param_index >= 0:
            self.send_param(m.param_index)
            return
        i = ps.index.get(_param_name(m))
        if i is not None:
            self.send_param(i)

    def _on_set(self, m) -> None:
        v = self.v
        ps = v.params
        name = _param_name(m)
        i = ps.index.get(name)
        if i is None:
            return
        d = ps.defs[name]
        value = v.flavour.decode_param(d.type, m.param_value)
        if name in ("MAV_SYS_ID", "SYSID_THISMAV"):
            v.statustext(WARNING, f"{name} takes effect after a restart")
            self.send_param(i)
            return
        ps.set(name, value)
        self.send_param(i)
