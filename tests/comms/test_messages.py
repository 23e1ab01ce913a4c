"""Messages: every schema round-trips; malformed, unknown and wrong-version input is dropped, logged
once and counted, and never raises out of a subscriber callback (also over real Zenoh)."""

import dataclasses
import logging
import threading

import msgpack
import pytest

from comms import messages as m
from comms.keys import Keys
from .conftest import wait_matching

FRAME = m.Frame(jpeg=b"\xff\xd8jpeg\xff\xd9", sim_time_s=3.25, position_m=(10.0, 20.0, 30.0),
                attitude_deg=(0.5, -1.0, 270.0), gimbal_deg=(45.0, 0.0), fire_share=0.12)
SAMPLES = [
    m.MotionCommand(robot=1, timestep=4, position_m=(5.0, -3.0, 1.0), position_is_offset=True, yaw_deg=-30.0,
                    yaw_is_offset=True, gimbal_tilt_deg=60.0, speed_factor=2.0, issued_at_s=12.5),
    m.ReadinessReport(robot=0, timestep=3, position_m=(1.0, 2.0, 3.0), yaw_deg=90.0, gimbal_tilt_deg=30.0,
                      cpu_freq_ratio=0.7, distance_to_rc_m=120.0, bandwidth_hz=2e7, rate_bps=3e7, prev_scs=0.4,
                      prev_elapsed_s=33.0, decision="offload", scs=0.55, motion_s=4.0, sensing_s=3.0,
                      computation_s=0.0, transmission_s=4.6, ready_at_s=44.6, fire_share_max=0.012),
    m.Cfa(sender=2, timestep=5, position_m=(100.0, 200.0, 40.0), yaw_deg=180.0, confidence=0.6, sent_at_s=50.0),
    m.OffloadBatch(robot=0, timestep=3, frames=(FRAME, FRAME), charged_bytes=33 * 519_000, sent_at_s=40.0),
    m.DetectionResult(robot=0, timestep=3, source="rc", model="full", confidences=(0.1, 0.9), scs=0.5),
    m.MissionControl(command="terminate", mission="default", reason="eta_min reached", at_s=90.0, success=True),
    m.LinkNotice(seq=3, dest="rc", topic="x", reason="no-path", at_s=1.0),
    m.TimeRequest(participant="uav/0", epoch=3, until_s=float("inf"), wake_on_message=True, sent=2, received=1,
                  notes={"mavlink_seq": 17}),
    m.TimeGrant(epoch=4, t_s=1.5, delivered={"rc": 2}),
]


@pytest.fixture(autouse=True)
def clear_counter():
    m.DROPPED.clear()
    m.DROPS.clear()
    yield
    m.DROPPED.clear()
    m.DROPS.clear()


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda x: type(x).__name__)
def test_round_trip(msg):
    assert m.decode(msg.encode()) == msg


def test_motion_command_carries_the_rcs_eta_prev_and_timestep_prev():
    cmd = m.MotionCommand(robot=0, timestep=7, position_m=(1.0, 2.0, 3.0), position_is_offset=False, yaw_deg=10.0,
                          yaw_is_offset=False, gimbal_tilt_deg=45.0, eta_prev=0.62, timestep_prev_s=14.25)
    back = m.decode(cmd.encode())
    assert back == cmd and (back.eta_prev, back.timestep_prev_s) == (0.62, 14.25)
    # A sender that does not know them says so with None, and the robot falls back to its own values.
    assert m.decode(SAMPLES[0].encode()).eta_prev is None and SAMPLES[0].timestep_prev_s is None
    # A command from a sender that knows them to be zero (k = 1) keeps them apart from "unknown".
    zero = m.decode(dataclasses.replace(cmd, eta_prev=0.0, timestep_prev_s=0.0).encode())
    assert zero.eta_prev == 0.0 and zero.timestep_prev_s == 0.0


def test_readiness_report_carries_the_windows_ground_truth():
    rep = m.decode(SAMPLES[1].encode())
    assert rep.fire_share_max == 0.012
    assert m.decode(dataclasses.replace(rep, fire_share_max=0.0).encode()).fire_share_max == 0.0
    assert m.decode(dataclasses.replace(rep, fire_share_max=None).encode()).fire_share_max is None  # take-off


def test_readiness_report_carries_the_robot_networks_estimate_or_none():
    rep = SAMPLES[1]
    assert rep.estimate is None and m.decode(rep.encode()).estimate is None       # heuristic, take-off
    with_estimate = dataclasses.replace(rep, estimate=-1.375)
    back = m.decode(with_estimate.encode())
    assert back == with_estimate and back.estimate == -1.375 and back.fire_share_max == 0.012
    # The field goes last, so every earlier field keeps its place on the wire.
    assert with_estimate._wire_fields()[:-1] == rep._wire_fields()[:-1] and rep._wire_fields()[-1] is None
    assert m.decode(dataclasses.replace(rep, estimate=0).encode()).estimate == 0.0  # an int is a float


def test_encoding_is_compact():
    batch = m.OffloadBatch(robot=0, timestep=0, frames=(FRAME,) * 33)
    overhead = len(batch.encode()) - 33 * len(FRAME.jpeg)
    assert overhead < 33 * 110  # nine float64 and a few bytes of framing per frame


def bad_payloads():
    good = SAMPLES[0].encode()
    code, version, fields = m.MotionCommand.TYPE, m.MotionCommand.VERSION, SAMPLES[0]._wire_fields()
    return {
        "garbage": (b"\x00\x01garbage", "malformed"),
        "empty": (b"", "malformed"),
        "truncated": (good[:-3], "malformed"),
        "not an envelope": (msgpack.packb({"a": 1}), "malformed"),
        "unknown type": (msgpack.packb([m.MAGIC, 999, 1, []]), "unknown-type"),
        "wrong version": (msgpack.packb([m.MAGIC, code, version + 1, fields]), "wrong-version"),
        # Trailing fields with defaults may be missing (an older sender); these have none.
        "missing required field": (msgpack.packb([m.MAGIC, code, version, fields[:6]]), "malformed"),
        "fields not a list": (msgpack.packb([m.MAGIC, code, version, 7]), "malformed"),
        "wrong field type": (msgpack.packb([m.MAGIC, code, version, ["one", *fields[1:]]]), "malformed"),
        "bad vector": (msgpack.packb([m.MAGIC, code, version, [1, 4, [1.0, 2.0], *fields[3:]]]), "malformed"),
        "bad enum": (msgpack.packb([m.MAGIC, m.MissionControl.TYPE, 1, ["explode", "x", "", 0.0, False]]),
                     "malformed"),
    }


@pytest.mark.parametrize("name", list(bad_payloads()))
def test_bad_input_is_dropped_logged_once_and_counted(name, caplog):
    payload, reason = bad_payloads()[name]
    with caplog.at_level(logging.WARNING, logger="comms.messages"):
        assert m.decode(payload, "test/key") is None
    assert m.DROPPED[reason] == 1 and sum(m.DROPPED.values()) == 1
    lines = [r for r in caplog.records if r.name == "comms.messages"]
    assert len(lines) == 1 and reason in lines[0].getMessage() and "test/key" in lines[0].getMessage()
    with pytest.raises(m.DecodeError):
        m.decode_strict(payload)


def test_guarded_callback_never_raises():
    class Sample:
        def __init__(self, data):
            self.key_expr, self.payload = "k", type("P", (), {"to_bytes": lambda s: data})()

    got = []
    cb = m.guarded(got.append, expect=m.Cfa)
    cb(Sample(b"junk"))
    cb(Sample(SAMPLES[0].encode()))      # a valid message of the wrong type
    cb(Sample(SAMPLES[2].encode()))
    boom = m.guarded(lambda msg: 1 / 0)
    boom(Sample(SAMPLES[2].encode()))
    assert got == [SAMPLES[2]]
    assert m.DROPPED == {"malformed": 1, "unexpected-type": 1, "handler-error": 1}


def test_subscriber_survives_malformed_messages_over_zenoh(zenoh_net):
    router, client = zenoh_net
    keys = Keys("msgtest")
    pub, sub_session = client(), client()
    got, done = [], threading.Event()

    def handler(msg):
        got.append(msg)
        if isinstance(msg, m.MissionControl):
            done.set()

    sub = sub_session.declare_subscriber(keys.control(), m.guarded(handler))
    wait_matching(pub, keys.control())
    for payload, _ in bad_payloads().values():
        pub.put(keys.control(), payload)
    pub.put(keys.control(), SAMPLES[5].encode())
    assert done.wait(5.0)
    assert got == [SAMPLES[5]]
    assert sum(m.DROPPED.values()) == len(bad_payloads())
    sub.undeclare()


# -- fleets of mixed versions ---------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class NewerReport(m.ReadinessReport):
    """ReadinessReport as a newer build has it: one field appended, with a default (the README's rule)."""
    battery_share: float = 1.0


@dataclasses.dataclass(frozen=True)
class NewerFrame(m.Frame):
    exposure_ms: float = 10.0


@dataclasses.dataclass(frozen=True)
class NewerBatch(m.OffloadBatch):
    frames: tuple[NewerFrame, ...] = ()
    codec: str = "jpeg"


NewerReport.TYPE, NewerReport.VERSION = m.ReadinessReport.TYPE, m.ReadinessReport.VERSION
NewerBatch.TYPE, NewerBatch.VERSION = m.OffloadBatch.TYPE, m.OffloadBatch.VERSION


def test_an_old_reader_takes_a_newer_senders_message_without_its_appended_fields():
    old = SAMPLES[1]
    new = NewerReport(**{f.name: getattr(old, f.name) for f in dataclasses.fields(old)}, battery_share=0.25)
    assert len(new._wire_fields()) == len(old._wire_fields()) + 1
    back = m.decode(new.encode())
    assert type(back) is m.ReadinessReport and back == old and m.DROPPED == {}
    # Nested records too: each frame of a newer batch carries a field the old Frame does not know.
    frames = tuple(NewerFrame(**{f.name: getattr(FRAME, f.name) for f in dataclasses.fields(FRAME)},
                              exposure_ms=2.5) for _ in range(3))
    batch = NewerBatch(robot=0, timestep=3, frames=frames, charged_bytes=7, sent_at_s=1.5, codec="webp")
    back = m.decode(batch.encode())
    assert back == m.OffloadBatch(robot=0, timestep=3, frames=(FRAME,) * 3, charged_bytes=7, sent_at_s=1.5)


def test_a_newer_reader_fills_an_older_senders_missing_trailing_fields(monkeypatch):
    # The newer build's registry decodes ReadinessReport as NewerReport.
    monkeypatch.setitem(m.REGISTRY, m.ReadinessReport.TYPE, NewerReport)
    monkeypatch.setitem(m.REGISTRY, m.OffloadBatch.TYPE, NewerBatch)
    old = SAMPLES[1]
    back = m.decode(old.encode())
    assert type(back) is NewerReport and back.battery_share == 1.0
    assert {f.name: getattr(back, f.name) for f in dataclasses.fields(old)} == dataclasses.asdict(old)
    back = m.decode(SAMPLES[3].encode())
    assert back.codec == "jpeg" and [f.exposure_ms for f in back.frames] == [10.0, 10.0]
    assert back.frames[0].jpeg == FRAME.jpeg and m.DROPPED == {}
    # An even older sender, before fire_share_max and estimate: both take their defaults (None).
    code, version, fields = old.TYPE, old.VERSION, old._wire_fields()
    older = m.decode(msgpack.packb([m.MAGIC, code, version, fields[:-2]]))
    assert older.fire_share_max is None and older.estimate is None and older.in_cfa is old.in_cfa


def test_mixed_versions_keep_refusing_unknown_types_and_versions():
    code, version, fields = m.ReadinessReport.TYPE, m.ReadinessReport.VERSION, SAMPLES[1]._wire_fields()
    with pytest.raises(m.DecodeError, match="wrong-version"):
        m.decode_strict(msgpack.packb([m.MAGIC, code, version + 1, [*fields, 0.5]]))
    with pytest.raises(m.DecodeError, match="unknown-type"):
        m.decode_strict(msgpack.packb([m.MAGIC, 250, 1, fields]))
    # An appended value is ignored, but the known fields are still checked.
    with pytest.raises(m.DecodeError, match="malformed"):
        m.decode_strict(msgpack.packb([m.MAGIC, code, version, ["zero", *fields[1:], 0.5]]))


# -- hostile floods: one line per kind, rate-limited, counted --------------------------------------------
def test_drops_log_once_per_kind_then_rate_limited_with_counts(caplog):
    wall = [100.0]
    drops = m.Drops(every_s=10.0, now=lambda: wall[0], logger=logging.getLogger("test.drops"))
    with caplog.at_level(logging.WARNING, logger="test.drops"):
        for i in range(1000):
            drops.reject("d3arc/x/control", "malformed", f"junk {i}")
            drops.reject("d3arc/x/control", "wrong-mission", "stop for 'other'")
            drops.reject("d3arc/x/radio/rx/rc", "malformed", "junk")
        assert len(caplog.records) == 3                    # one per kind, however many came
        wall[0] += 10.5
        drops.reject("d3arc/x/control", "malformed", "junk last")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4 and "1000 messages on d3arc/x/control: malformed" in lines[-1]
    assert "1001 in all" in lines[-1] and "junk last" in lines[-1]
    assert drops.snapshot() == {"d3arc/x/control: malformed": 1001, "d3arc/x/control: wrong-mission": 1000,
                                "d3arc/x/radio/rx/rc: malformed": 1000}
    assert drops.totals_line().startswith("3001 messages dropped: ")
    assert m.Drops().totals_line() == "no message dropped"


def test_a_flood_on_ever_new_keys_shares_one_kind():
    drops = m.Drops(logger=logging.getLogger("test.drops"))
    for i in range(m.MAX_DROP_KINDS + 50):
        drops.reject(f"d3arc/x/radio/tx/n{i}", "malformed")
    counts = drops.snapshot()
    assert len(counts) == m.MAX_DROP_KINDS + 1 and counts["(other keys): malformed"] == 50


def test_a_time_request_may_wait_forever_but_no_lockstep_time_is_nan():
    grant = m.TimeGrant(epoch=10**9, t_s=float("nan"), delivered={})
    assert m.decode(grant.encode(), "d3arc/x/clock") is None
    assert m.DROPS.snapshot() == {"d3arc/x/clock: non-finite": 1} and m.DROPPED == {"non-finite": 1}
    req = m.TimeRequest(participant="uav/0", epoch=1, until_s=float("inf"), wake_on_message=True, sent=0, received=0)
    assert m.decode(req.encode()) == req            # inf is a time ("nothing to do before a message")
    req_nan = dataclasses.replace(req, until_s=float("nan"))
    assert m.decode(req_nan.encode()) is None and m.DROPPED == {"nan": 1, "non-finite": 1}


NAN, INF = float("nan"), float("inf")
REPORT, CFA, BATCH, DETECTION, CONTROL, NOTICE, GRANT = (SAMPLES[i] for i in (1, 2, 3, 4, 5, 6, 8))
ENVELOPE = m.RadioEnvelope(src="uav/0", dest="rc", seq=1, topic="state", payload=b"x", sent_at_s=1.0,
                           delivered_at_s=2.0)
OUT = m.RobotOut(robot=0, reason="crashed", at_s=3.0)
# (message, field, a value with a NaN or an infinity in it, the field as the error names it)
NON_FINITE = [
    (SAMPLES[0], "position_m", (5.0, NAN, 1.0), "MotionCommand.position_m[1]"),
    (SAMPLES[0], "yaw_deg", NAN, "MotionCommand.yaw_deg"),
    (SAMPLES[0], "gimbal_tilt_deg", -INF, "MotionCommand.gimbal_tilt_deg"),
    (SAMPLES[0], "speed_factor", INF, "MotionCommand.speed_factor"),
    (SAMPLES[0], "issued_at_s", NAN, "MotionCommand.issued_at_s"),
    (SAMPLES[0], "eta_prev", NAN, "MotionCommand.eta_prev"),
    (SAMPLES[0], "timestep_prev_s", INF, "MotionCommand.timestep_prev_s"),
    *[(REPORT, f, INF if i % 2 else NAN, f"ReadinessReport.{f}") for i, f in enumerate(m.ReadinessReport.FINITE)
      if f != "position_m"],
    (REPORT, "position_m", (INF, 2.0, 3.0), "ReadinessReport.position_m[0]"),
    (CFA, "position_m", (1.0, 2.0, NAN), "Cfa.position_m[2]"),
    (CFA, "confidence", INF, "Cfa.confidence"),
    (CFA, "yaw_deg", NAN, "Cfa.yaw_deg"),
    (BATCH, "sent_at_s", INF, "OffloadBatch.sent_at_s"),
    (BATCH, "frames", (FRAME, dataclasses.replace(FRAME, position_m=(NAN, 0.0, 0.0))),
     "OffloadBatch.frames[1].position_m[0]"),
    (BATCH, "frames", (dataclasses.replace(FRAME, sim_time_s=INF),), "OffloadBatch.frames[0].sim_time_s"),
    (DETECTION, "confidences", (0.1, NAN), "DetectionResult.confidences[1]"),
    (DETECTION, "scs", INF, "DetectionResult.scs"),
    (CONTROL, "at_s", NAN, "MissionControl.at_s"),
    (NOTICE, "at_s", INF, "LinkNotice.at_s"),
    (OUT, "at_s", NAN, "RobotOut.at_s"),
    (GRANT, "t_s", INF, "TimeGrant.t_s"),
    (ENVELOPE, "sent_at_s", NAN, "RadioEnvelope.sent_at_s"),
    (ENVELOPE, "delivered_at_s", INF, "RadioEnvelope.delivered_at_s"),
]


@pytest.mark.parametrize("msg,name,value,where", NON_FINITE, ids=lambda x: x if isinstance(x, str) else "")
def test_a_nan_or_an_infinity_in_a_position_target_time_or_confidence_is_refused(msg, name, value, where):
    bad = dataclasses.replace(msg, **{name: value})
    with pytest.raises(ValueError, match=r"non-finite: " + where.replace("[", r"\[").replace("]", r"\]")):
        m.decode_strict(bad.encode())
    assert m.decode(bad.encode(), "d3arc/x/radio/rx/rc") is None
    assert m.DROPS.snapshot() == {"d3arc/x/radio/rx/rc: non-finite": 1} and m.DROPPED == {"non-finite": 1}


def test_the_finite_check_leaves_valid_messages_and_their_bytes_alone():
    # What every sender sends today: same bytes as before the check (the encoder is untouched), and decoded.
    assert SAMPLES[0].encode() == msgpack.packb([m.MAGIC, 1, 1, SAMPLES[0]._wire_fields()], use_bin_type=True)
    for msg in [*SAMPLES, ENVELOPE, OUT, dataclasses.replace(REPORT, estimate=NAN)]:
        back = m.decode(msg.encode())
        assert back is not None and back.encode() == msg.encode(), msg
    # None stays "unknown", and a real camera's unknown attitude (NaN) is not a position or a time.
    real = dataclasses.replace(FRAME, fire_share=None, attitude_deg=(NAN, 0.0, 0.0), gimbal_deg=(NAN, 0.0))
    assert m.decode(dataclasses.replace(BATCH, frames=(real,)).encode()) is not None
    # A transfer record's NaN distance (no path) and infinite rate (a message that takes no time) are meant.
    rec = m.TransferRecord(src="rc", dest="uav/0", seq=1, topic="cmd", charged_bytes=0, distance_m=NAN,
                           rate_bps=INF, start_s=0.0, end_s=0.0, delivered=True)
    assert m.decode(rec.encode()) is not None and m.DROPPED == {}


def test_a_control_message_for_another_mission_is_dropped():
    ok = m.MissionControl(command="stop", mission="mine")
    assert m.of_mission(ok, "mine", "k") and m.DROPPED == {}
    assert not m.of_mission(dataclasses.replace(ok, mission="theirs"), "mine", "d3arc/mine/control")
    assert m.DROPS.snapshot() == {"d3arc/mine/control: wrong-mission": 1}


def test_guarded_names_the_kind_by_the_subscribed_pattern():
    class Sample:
        def __init__(self, key, data):
            self.key_expr, self.payload = key, type("P", (), {"to_bytes": lambda s: data})()

    cb = m.guarded(lambda msg: None, m.RadioEnvelope, where="d3arc/x/radio/tx/**")
    for i in range(20):
        cb(Sample(f"d3arc/x/radio/tx/uav/{i}", b"junk"))
    assert m.DROPS.snapshot() == {"d3arc/x/radio/tx/**: malformed": 20}


def test_a_frame_without_ground_truth_travels_and_a_simulated_one_keeps_its_bytes():
    # Simulated frames: the same positional list as before fire_share could be None, byte for byte.
    sim = m.Frame(jpeg=b"j", sim_time_s=1.5, position_m=(1.0, 2.0, 3.0), attitude_deg=(0.0, 0.0, 90.0),
                  gimbal_deg=(30.0, 0.0), fire_share=0.25)
    batch = m.OffloadBatch(robot=0, timestep=0, frames=(sim,))
    assert batch.encode() == msgpack.packb([b"D3", 4, 1, [0, 0, [[b"j", 1.5, [1.0, 2.0, 3.0], [0.0, 0.0, 90.0],
                                                                  [30.0, 0.0], 0.25]], 0, 0.0]], use_bin_type=True)
    real = dataclasses.replace(sim, fire_share=None)       # uav-camera: nobody knows the fire's share
    decoded = m.decode(m.OffloadBatch(robot=0, timestep=0, frames=(real,)).encode())
    assert decoded.frames[0].fire_share is None and decoded.frames[0] == real
