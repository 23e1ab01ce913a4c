"""The campaign's plan and its records, without running a mission: which missions a request holds,
and how the folder survives a kill and refuses another request."""

from __future__ import annotations

import json

import pytest

from d3arc.config import ConfigError
from launcher.campaign.plan import CampaignRequest, Variation, plan
from launcher.campaign.store import CampaignError, CampaignStore


def request(**kw) -> CampaignRequest:
    return CampaignRequest(**{"missions": 2, "first_seed": 3, **kw})


def test_the_missions_are_the_cross_product_with_the_same_seeds_per_setup():
    req = request(variations=(Variation.parse("mission.strategy=random,ch-rbs"),
                              Variation.parse("mission.robots=1,3")), overrides=("mission.time_limit_s=60",))
    missions = plan(req)
    assert len(missions) == 2 * 2 * 2
    setups = {m.setup for m in missions}
    assert len(setups) == 4
    for setup in setups:
        assert sorted(m.seed for m in missions if m.setup == setup) == [3, 4]
    m = next(m for m in missions if dict(m.setup) == {"mission.strategy": "ch-rbs", "mission.robots": "3"}
             and m.seed == 4)
    assert m.id == "strategy-ch-rbs_robots-3_s0004"
    assert m.overrides(req) == ["mission.time_limit_s=60", "mission.strategy=ch-rbs", "mission.robots=3",
                                "mission.seed=4"]
    assert len({m.id for m in missions}) == len(missions)


def test_a_bad_variation_fails_before_anything_runs_and_names_the_setup():
    with pytest.raises(ConfigError, match=r"--vary: mission.robots: .*in the setup mission.robots=0"):
        plan(request(variations=(Variation.parse("mission.robots=2,0"),)))
    with pytest.raises(ConfigError, match="expected section.key=V1,V2"):
        Variation.parse("mission.robots")
    with pytest.raises(ConfigError, match="seeds come from"):
        request(variations=(Variation.parse("mission.seed=1,2"),))
    with pytest.raises(ConfigError, match="at least 1 mission"):
        request(missions=0)


def test_a_record_torn_by_a_kill_is_dropped_and_the_last_record_of_an_id_counts(tmp_path):
    store = CampaignStore(tmp_path)
    store.open(request())
    store.append({"id": "s0003", "status": "failed", "error": "x"})
    store.append({"id": "s0003", "status": "ok"})
    with open(store.records_path, "a") as f:
        f.write('{"id": "s0004", "stat')            # the runner was killed mid-line
    store.open(request())
    assert store.records() == {"s0003": {"id": "s0003", "status": "ok"}}
    store.append({"id": "s0004", "status": "ok"})
    assert [json.loads(x)["id"] for x in store.records_path.read_text().splitlines()] == ["s0003", "s0003", "s0004"]


def test_a_folder_made_for_another_request_is_refused(tmp_path):
    CampaignStore(tmp_path).open(request())
    CampaignStore(tmp_path).open(request())          # the same request goes on
    with pytest.raises(CampaignError, match="holds another campaign"):
        CampaignStore(tmp_path).open(request(missions=5))
