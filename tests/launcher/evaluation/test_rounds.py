"""The three rounds as campaign requests (no mission runs): their setups and seeds, what a --set may
change, the networks they need, and the folder that remembers which networks its missions ran with."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from d3arc.config import ConfigError, load
from d3arc.decision import rfnn
from launcher.campaign.plan import plan
from launcher.campaign.runner import Options
from launcher.campaign.store import CampaignError
from launcher.evaluation.rounds import (EVAL_FILE, ROUNDS, claim_folder, eval_identity, network_files, request,
                                        run_round, strategies)


def _resolved(req, mission):
    return load(req.scenario, mission.overrides(req))


@pytest.mark.parametrize("name, setups, per_setup", [("single-robot", 3, 100), ("cooperation", 8, 100),
                                                      ("baselines", 3, 300)])
def test_every_setup_of_a_round_meets_the_same_seeds_from_1(name, setups, per_setup):
    missions = plan(request(ROUNDS[name]))
    by_setup = {}
    for m in missions:
        by_setup.setdefault(m.setup, []).append(m.seed)
    assert len(by_setup) == setups
    assert all(seeds == list(range(1, per_setup + 1)) for seeds in by_setup.values())


def test_the_rounds_are_the_papers():
    req = request(ROUNDS["single-robot"], missions=1)
    configs = [_resolved(req, m) for m in plan(req)]
    assert [c.mission.time_limit_s for c in configs] == [180.0, 300.0, 600.0]
    assert all(c.mission.robots == 1 and c.mission.strategy == "d3arc" and c.mission.limited_detection_share == 0
               for c in configs)
    req = request(ROUNDS["cooperation"], missions=1)
    configs = [_resolved(req, m) for m in plan(req)]
    assert sorted({(c.mission.robots, c.mission.strategy) for c in configs}) == [
        (n, s) for n in (1, 2, 3, 4) for s in ("d3ar", "d3arc")]
    assert all(c.mission.time_limit_s == 180.0 and c.mission.limited_detection_share == 0.5 for c in configs)
    req = request(ROUNDS["baselines"], missions=1)
    configs = [_resolved(req, m) for m in plan(req)]
    assert [c.mission.strategy for c in configs] == ["d3arc", "d3ar", "ch-rbs"]
    assert all(c.mission.robots == 3 and c.mission.time_limit_s == 180.0 for c in configs)


def test_a_set_changes_the_round_but_not_what_it_varies():
    req = request(ROUNDS["baselines"], missions=1, overrides=["mission.time_limit_s=20", "d3arc.candidates=50"])
    config = _resolved(req, plan(req)[0])
    assert config.mission.time_limit_s == 20.0 and config.d3arc.candidates == 50
    with pytest.raises(ConfigError, match="the baselines round varies it"):
        request(ROUNDS["baselines"], overrides=["mission.strategy=random"])


def test_the_networks_a_round_needs(tmp_path):
    assert strategies(request(ROUNDS["baselines"], missions=1)) == {"d3arc", "d3ar", "ch-rbs"}
    names = [p.name for p in network_files(tmp_path, {"d3arc", "ch-rbs"})]
    assert names == [rfnn.FILE_NAMES["rc"], rfnn.FILE_NAMES["robot"], rfnn.NORMALISER_FILE]
    assert [p.name for p in network_files(tmp_path, {"d3ar"})] == [rfnn.FILE_NAMES["rc"], rfnn.FILE_NAMES["robot"]]
    assert network_files(tmp_path, {"ch-rbs"}) == []


def test_missing_networks_stop_the_round_before_anything_runs(tmp_path):
    rnd = ROUNDS["baselines"]
    err = io.StringIO()
    status = run_round(rnd, request(rnd, missions=1), tmp_path / "out", Options(), models=tmp_path / "none",
                       stdout=io.StringIO(), stderr=err)
    assert status == 2
    assert "needs trained networks" in err.getvalue() and rfnn.FILE_NAMES["rc"] in err.getvalue()
    assert not (tmp_path / "out").exists()


def _networks(folder: Path, content: str) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    files = [folder / rfnn.FILE_NAMES["rc"], folder / rfnn.FILE_NAMES["robot"]]
    for f in files:
        f.write_text(content)
    return files


def test_a_round_folder_refuses_missions_with_other_networks(tmp_path):
    rnd = ROUNDS["baselines"]
    out = tmp_path / "out"
    first = _networks(tmp_path / "a", "one")
    claim_folder(out, eval_identity(rnd, tmp_path / "a", first))
    assert json.loads((out / EVAL_FILE).read_text())["round"] == "baselines"
    claim_folder(out, eval_identity(rnd, tmp_path / "a", first))          # the same again: fine
    # The same files elsewhere are the same networks.
    claim_folder(out, eval_identity(rnd, tmp_path / "copy", _networks(tmp_path / "copy", "one")))
    with pytest.raises(CampaignError, match="other networks"):
        claim_folder(out, eval_identity(rnd, tmp_path / "b", _networks(tmp_path / "b", "two")))
    with pytest.raises(CampaignError, match="holds the baselines round"):
        claim_folder(out, eval_identity(ROUNDS["cooperation"], tmp_path / "a", first))
