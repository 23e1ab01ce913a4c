"""pymavlink's ``MAVLink.<message>_send``, packed from pymavlink's own tables.

    mav = FastPacking(mavlink.MAVLink(wire, srcSystem=1, srcComponent=1))
    mav.attitude_send(time_boot_ms=..., roll=..., ...)      # the same bytes, the same sequence numbers

pymavlink builds a message object for every message it sends and packs it through a generic routine;
for the vehicle's telemetry streams (about 150 messages per simulated second per vehicle) that was a
tenth of the physics thread. Here each message is packed straight from the class's struct layout,
wire order, array lengths and CRC_EXTRA, with MAVLink 2's zero truncation, into the bytes pymavlink
would send (tests/flight_sim/autopilot/test_packing.py compares them). pymavlink still sends whatever this does
not vouch for: text fields, signed links, MAVLink 1, a send callback. Everything else on the object
is pymavlink's.
"""

from __future__ import annotations

import inspect
import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_BY_NAME = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}


class FastPacking:
    def __init__(self, mav: mavlink.MAVLink):
        self.__dict__["_mav"] = mav

    def __getattr__(self, name: str):
        attr = getattr(self._mav, name)
        if name.endswith("_send") and callable(attr):
            fast = self._sender(name, attr)
            if fast is not None:
                self.__dict__[name] = fast    # found directly from now on
                return fast
        return attr

    def __setattr__(self, name: str, value) -> None:
        setattr(self._mav, name, value)

    def _sender(self, name: str, slow):
        cls = _BY_NAME.get(name[:-len("_send")].upper())
        if cls is None or any(t.startswith("char") for t in cls.fieldtypes) or float(mavlink.WIRE_PROTOCOL_VERSION) != 2.0:
            return None
        params = [(p.name, p.default) for p in inspect.signature(slow).parameters.values() if p.name != "force_mavlink1"]
        if [p for p, _ in params] != list(cls.fieldnames):
            return None
        # Wire order: (index of the field in the send's arguments, array length or 0 for a scalar).
        wire = tuple((cls.fieldnames.index(f), n) for f, n in zip(cls.ordered_fieldnames, cls.array_lengths))
        unpacker, crc_extra, msg_id = cls.unpacker, bytes((cls.crc_extra,)), cls.id
        mav, empty = self._mav, inspect.Parameter.empty
        x25crc = mavlink.x25crc

        def send(*args, force_mavlink1: bool = False, **kwargs) -> None:
            if force_mavlink1 or mav.signing.sign_outgoing or mav.send_callback is not None:
                return slow(*args, force_mavlink1=force_mavlink1, **kwargs)
            values = list(args)
            for pname, default in params[len(args):]:
                value = kwargs.pop(pname, default)
                if value is empty:
                    raise TypeError(f"{name}() missing argument {pname!r}")
                values.append(value)
            if kwargs:
                raise TypeError(f"{name}() got unexpected arguments {sorted(kwargs)}")
            flat = []
            for index, length in wire:
                if length:
                    v = values[index]
                    flat.extend(v[k] for k in range(length))
                else:
                    flat.append(values[index])
            payload = unpacker.pack(*flat)
            n = len(payload)
            while n > 1 and payload[n - 1] == 0:
                n -= 1
            buf = _HEADER.pack(253, n, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF,
                               msg_id >> 16) + payload[:n]
            buf += _CRC.pack(x25crc(buf[1:] + crc_extra).crc)
            mav.file.write(buf)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)

        return send


__all__ = ["FastPacking"]
