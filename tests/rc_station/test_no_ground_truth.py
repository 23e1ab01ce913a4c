"""Real cameras carry no ground truth (Frame.fire_share None): the RC's records and the mission summary
then say a success's false positive is unknown, instead of judging every success a false positive."""

import pytest

from comms.messages import Frame, OffloadBatch
from d3arc.metrics import false_positive_word, summarise, window_fire_share
from rc_station.station import decode_frames

from .test_core import core, of_type, report


def _frames(*shares):
    return tuple(Frame(jpeg=b"j", sim_time_s=0.0, position_m=(0.0, 0.0, 0.0), attitude_deg=(0.0, 0.0, 0.0),
                       gimbal_deg=(0.0, 0.0), fire_share=s) for s in shares)


def test_a_window_with_a_frame_without_ground_truth_has_none():
    assert window_fire_share(_frames(None, None)) is None
    assert window_fire_share(_frames(0.0, None)) is None     # not "no fire": a frame nobody judged
    assert window_fire_share(_frames(0.0, 0.0)) == 0.0
    assert decode_frames(OffloadBatch(robot=0, timestep=1, frames=_frames(None)))[1] is None


@pytest.mark.parametrize("offloaded", [True, False])
def test_a_success_on_real_frames_is_no_known_false_positive(offloaded):
    rc, log = core()
    rc.on_report(report(0, 0, 0.0), 0.0)
    share = window_fire_share(_frames(None, None))       # what the RC and the agent make of real frames
    for task, t in ((1, 10.0), (2, 20.0)):
        if offloaded:
            rc.on_remote_detection(0, task, [0.9] * 33, 0.9, t - 1, fire_share=share)
        rc.on_report(report(0, task, t, scs=0.9, decision="offload" if offloaded else "full", fire_share=share), t)
    s = summarise(log.records)
    assert s["success"] and s["false_positive"] is None and false_positive_word(s) == "unknown"
    assert s["tufd_s"] == pytest.approx(10.0)             # an unknown window still counts as the first detection
    assert all(r["fire_share_max"] is None for r in of_type(log, "report"))


def test_the_word_for_each_verdict():
    assert [false_positive_word(s) for s in ({"success": True, "false_positive": True},
                                             {"success": True, "false_positive": False},
                                             {"success": True, "false_positive": None},
                                             {"success": False, "false_positive": False})] == ["yes", "no", "unknown", "no"]
