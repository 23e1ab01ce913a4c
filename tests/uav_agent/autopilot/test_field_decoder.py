"""The transport's field decoder (uav_agent/autopilot/transport.py, FieldDecoder) gives exactly what
pymavlink's decode(frame).to_dict() gives, for every message the link listens to that it takes, and
leaves to pymavlink what it cannot vouch for."""

import random

import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.mavlink_random import has_text, random_fields
from uav_agent.autopilot.link import SUBSCRIBED
from uav_agent.autopilot.transport import FieldDecoder, frames

def _one_frame(buf: bytes):
    (start, end, _seq, _sysid, msgid), = list(frames(buf))
    return start, end, msgid


@pytest.mark.parametrize("name", sorted(SUBSCRIBED))
def test_the_same_fields_as_pymavlink(name):
    cls = mavlink.mavlink_map[SUBSCRIBED[name]]
    rng = random.Random(name)
    packer = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    decoder, reference = FieldDecoder(), mavlink.MAVLink(None)
    for _ in range(200):
        buf = cls(*random_fields(rng, cls)).pack(packer)
        start, end, msgid = _one_frame(buf)
        fields = decoder.fields(buf, start, end, msgid)
        if has_text(cls):
            # A sound frame, left to pymavlink all the same: text fields are its to turn into str.
            assert fields is None and reference.decode(bytearray(buf)).get_type() == name
        else:
            # Zeros at the payload's end travel truncated (MAVLink 2): those frames are shorter.
            assert fields == reference.decode(bytearray(buf)).to_dict()


def test_what_does_not_check_out_is_left_to_pymavlink():
    packer = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    buf = bytearray(packer.attitude_encode(1000, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(packer))
    decoder = FieldDecoder()
    start, end, msgid = _one_frame(bytes(buf))
    assert decoder.fields(bytes(buf), start, end, msgid)["yaw"] == pytest.approx(0.3)
    bad = bytearray(buf)
    bad[12] ^= 0x40                                   # a payload bit flipped: the CRC says so
    assert decoder.fields(bytes(bad), start, end, msgid) is None
    with pytest.raises(mavlink.MAVError):
        mavlink.MAVLink(None).decode(bad)
    assert decoder.fields(bytes(buf[:-3]), start, end, msgid) is None    # cut short
    signed = bytearray(buf)
    signed[2] |= mavlink.MAVLINK_IFLAG_SIGNED
    assert decoder.fields(bytes(signed), start, end, msgid) is None
    assert decoder.fields(bytes(buf), start, end, 999999) is None          # not in the dialect
