"""MAVLink 2 signing on the vehicle, as PX4 (MAV_SIGN_CFG) and ArduPilot (SETUP_SIGNING) do it.

With a key every outgoing packet is signed and every incoming one checked by pymavlink: a wrong
signature, an unsigned packet (MAVLink 1 included) or a timestamp that does not move a stream
(link id, system, component) forward is dropped before dispatch, so it gets no ACK and has no effect.
A new stream may start up to a minute behind the vehicle's clock (pymavlink's window; PX4 and ArduPilot
allow about as much). The one message both autopilots take unsigned on a radio link is RADIO_STATUS
(a SiK radio's own, which cannot sign); they also take anything on USB, which the simulator has not.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from d3arc.config.keys import signing_time

UNSIGNED_ACCEPTED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def _accept_unsigned(_mav, msgid: int) -> bool:
    return msgid in UNSIGNED_ACCEPTED


def sign_and_check(mav, key: bytes, *, sign_outgoing: bool, link_id: int = 0) -> None:
    """Give one pymavlink ``MAVLink`` object the key (what ``mavutil``'s ``setup_signing`` sets)."""
    s = mav.signing
    s.secret_key = key
    s.sign_outgoing = sign_outgoing
    s.allow_unsigned_callback = _accept_unsigned
    s.link_id = link_id
    s.timestamp = signing_time()


def advance_clock(mav) -> None:
    """Keep the signing clock at least at the present, as PX4's follows its own clock: pymavlink only
    counts up per packet, and a clock left behind would take in new streams older than a minute."""
    now = signing_time()
    if mav.signing.timestamp < now:
        mav.signing.timestamp = now
