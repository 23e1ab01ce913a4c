"""flight-sim's packing (flight_sim/autopilot/packing.py) sends exactly the bytes pymavlink sends, for
every message of the dialect it packs itself, and leaves the rest to pymavlink."""

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flight_sim.autopilot.packing import FastPacking
from tests.mavlink_random import has_text, random_fields


class Capture:
    def __init__(self):
        self.out = []

    def write(self, buf):
        self.out.append(bytes(buf))


def _pair():
    a, b = Capture(), Capture()
    return a, mavlink.MAVLink(a, srcSystem=3, srcComponent=1), b, FastPacking(mavlink.MAVLink(b, srcSystem=3, srcComponent=1))


@pytest.mark.parametrize("cls", [c for c in mavlink.mavlink_map.values() if not has_text(c)],
                         ids=lambda c: c.msgname)
def test_the_bytes_pymavlink_sends(cls):
    rng = random.Random(cls.msgname)
    ref_out, ref, fast_out, fast = _pair()
    name = cls.msgname.lower() + "_send"
    for k in range(300):
        values = random_fields(rng, cls)
        if k % 2:
            getattr(ref, name)(*values)
            getattr(fast, name)(*values)
        else:
            kwargs = dict(zip(cls.fieldnames, values))
            getattr(ref, name)(**kwargs)
            getattr(fast, name)(**kwargs)
    assert fast_out.out == ref_out.out                # sequence numbers wrapping past 255 included
    assert (fast.seq, fast.total_packets_sent, fast.total_bytes_sent) == (ref.seq, ref.total_packets_sent,
                                                                          ref.total_bytes_sent)
    assert name in vars(fast)                          # packed here, not by pymavlink


def test_text_signing_and_mavlink1_go_through_pymavlink():
    ref_out, ref, fast_out, fast = _pair()
    fast.statustext_send(mavlink.MAV_SEVERITY_INFO, b"Takeoff complete")
    ref.statustext_send(mavlink.MAV_SEVERITY_INFO, b"Takeoff complete")
    assert "statustext_send" not in vars(fast) and fast_out.out == ref_out.out
    heartbeat = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY)
    fast.heartbeat_send(*heartbeat, force_mavlink1=True)
    ref.heartbeat_send(*heartbeat, force_mavlink1=True)
    assert fast_out.out == ref_out.out and fast_out.out[-1][0] == mavlink.PROTOCOL_MARKER_V1
    for m in (ref, fast):
        m.signing.secret_key = bytes(32)
        m.signing.sign_outgoing = True
        m.signing.timestamp = 1000
        m.attitude_send(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert fast_out.out == ref_out.out and fast_out.out[-1][2] & mavlink.MAVLINK_IFLAG_SIGNED   # by pymavlink
    with pytest.raises(TypeError):
        fast.attitude_send(1, 0.1)                     # the missing arguments are named, as pymavlink would
