"""The fifteen metrics on a synthetic campaign whose values were worked out by hand, and their
intervals: seeded bootstrap for means, Wilson for rates."""

from __future__ import annotations

import pytest

from launcher.campaign.store import CampaignStore, robot_metrics
from launcher.evaluation.metrics import METRICS, bootstrap, robot_count, setup_metrics, wilson

# conftest.py's D3ARC missions. Per robot (2 robots): busy 40, 60, 100, 100 s; computation 15, 30, 40,
# 30; transmission 5, 0, 10, 10; movement 20, 30, 50, 60. Movement share 0.5, 0.5, 0.5, 0.6; computation
# 0.375, 0.5, 0.4, 0.3; transmission 0.125, 0, 0.1, 0.1. Two time limits; one valid success and one
# false-positive success; TUFD 40 and 150 s; durations 60, 90, 180, 180 s; MSCS of the successes 0.8,
# 0.9; MLFA 80, 70, 60 (one null).
D3ARC_EXPECTED = {
    "total_time_min": 75.0 / 60, "computation_time_min": 28.75 / 60, "transmission_time_min": 6.25 / 60,
    "movement_time_min": 40.0 / 60, "mtlr_pct": 50.0, "tufd_min": 95.0 / 60, "md_avg_min": 127.5 / 60,
    "md_median_min": 135.0 / 60, "mtp_pct": 52.5, "ctp_pct": 39.375, "ttp_pct": 8.125, "fpds_pct": 25.0,
    "mscs_pct": 85.0, "mlfa_pct": 70.0, "msr_pct": 25.0,
}
# The ch-rbs missions: a success whose false-positive flag is unknown counts as valid; no MLFA.
CH_RBS_EXPECTED = {
    "total_time_min": 70.0 / 60, "computation_time_min": 35.0 / 60, "transmission_time_min": 0.0,
    "movement_time_min": 35.0 / 60, "mtlr_pct": 50.0, "tufd_min": 100.0 / 60, "md_avg_min": 2.5,
    "md_median_min": 2.5, "mtp_pct": 50.0, "ctp_pct": 50.0, "ttp_pct": 0.0, "fpds_pct": 0.0, "mscs_pct": 77.0,
    "mlfa_pct": None, "msr_pct": 50.0,
}


def _setups(folder):
    recs = CampaignStore(folder).records().values()
    return {s: [r for r in recs if r["setup"]["mission.strategy"] == s] for s in ("d3arc", "ch-rbs")}


@pytest.mark.parametrize("strategy, expected", [("d3arc", D3ARC_EXPECTED), ("ch-rbs", CH_RBS_EXPECTED)])
def test_each_metric_is_the_hand_computed_value(synthetic_campaign, strategy, expected):
    got = setup_metrics(_setups(synthetic_campaign)[strategy])
    assert list(got) == [m.key for m in METRICS] and len(got) == 15
    for key, value in expected.items():
        if value is None:
            assert got[key].value is None and got[key].n == 0, key
        else:
            assert got[key].value == pytest.approx(value), key
            assert got[key].lo <= got[key].value + 1e-9 and got[key].value <= got[key].hi + 1e-9, key


def test_how_many_missions_each_metric_is_over(synthetic_campaign):
    got = setup_metrics(_setups(synthetic_campaign)["d3arc"])
    # The failed mission is in no metric; TUFD, MSCS and MLFA only where a mission gives one.
    assert got["md_avg_min"].n == 4 and got["msr_pct"].n == 4
    assert got["tufd_min"].n == 2 and got["mscs_pct"].n == 2 and got["mlfa_pct"].n == 3


def test_rates_have_wilson_intervals(synthetic_campaign):
    got = setup_metrics(_setups(synthetic_campaign)["d3arc"])
    # Wilson score intervals of 1/4 and 2/4 at 95 %.
    assert (got["msr_pct"].lo, got["msr_pct"].hi) == pytest.approx((4.559, 69.936), abs=1e-3)
    assert (got["mtlr_pct"].lo, got["mtlr_pct"].hi) == pytest.approx((15.004, 84.996), abs=1e-3)
    none = wilson(0, 4)
    assert none.value == 0.0 and none.lo == 0.0 and none.hi == pytest.approx(0.48989, abs=1e-5)
    assert wilson(0, 0).value is None


def test_the_bootstrap_is_seeded_and_brackets_the_mean():
    values = [1.0, 2.0, 3.0, 10.0, 4.0, 5.0]
    a, b = bootstrap(values), bootstrap(values)
    assert a == b
    assert a.value == pytest.approx(25.0 / 6) and a.lo < a.value < a.hi
    assert 1.0 <= a.lo and a.hi <= 10.0
    assert bootstrap([2.0, 2.0, 2.0]).lo == bootstrap([2.0, 2.0, 2.0]).hi == 2.0
    one = bootstrap([7.0])
    assert (one.value, one.lo, one.hi, one.n) == (7.0, 7.0, 7.0, 1)
    assert bootstrap([None, None]).value is None


def test_the_robot_count_comes_from_the_record_or_its_overrides():
    assert robot_count({"robots": {"0": {}, "1": {}, "2": {}}}) == 3
    # A record from before the robots block: the mission.robots override, the last one winning.
    assert robot_count({"overrides": ["mission.robots=2", "mission.robots=4", "mission.seed=1"]}) == 4
    assert robot_count({"overrides": ["mission.seed=1"]}) is None


def test_the_record_carries_each_robots_numbers_but_not_its_words():
    summary = {"robots": {"0": {"tasks": 3, "lost": True, "lost_because": "crashed", "lfa": None, "lfa_rc_mae": 0.2,
                                "movement_time_s": 12.5}}}
    assert robot_metrics(summary) == {"0": {"tasks": 3, "lost": True, "lfa": None, "lfa_rc_mae": 0.2,
                                            "movement_time_s": 12.5}}
