"""The paper's three evaluation rounds as campaigns (``d3arc eval ROUND``).

Each round is a ``CampaignRequest``: fixed overrides, the varied factor(s) and M seeds per setup from
``FIRST_SEED``, every setup on the same seeds (launcher/campaign/plan.py), far below the warm-up's
seeds (1,000,000 on), so that no evaluation mission repeats a mission the networks were trained on.

| round | fixed | varied | M |
|---|---|---|---|
| ``single-robot`` | 1 robot, standard detection (no limited-detection share), D3ARC | time limit 3, 5, 10 min | 100 |
| ``cooperation`` | 3 min, up to 50 % limited-detection robots (the scenario's draw) | 1-4 robots x D3ARC / D3AR | 100 |
| ``baselines`` | 3 robots, 3 min | D3ARC, D3AR, CH-RBS | 300 |

"D3ARC without its cooperative mechanisms" (round 2) is the ``d3ar`` strategy: the same networks and
early completion with coverage efficiency and call-for-aid off (``d3arc.decision.policies.MECHANISMS``).

The round's folder also holds ``eval.json``: the round and the trained networks its missions loaded
(path and SHA-256 of each file), checked when the folder is run again, so that one round's missions
never mix two sets of networks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from d3arc.config import ConfigError, load
from d3arc.decision import rfnn
from d3arc.decision.policies import needs_networks

from ..campaign.plan import CampaignRequest, Variation, plan
from ..campaign.runner import Options, run
from ..campaign.store import CampaignError, CampaignStore

# Seeds 1 .. M: far from the warm-up's, which start at 1,000,000.
FIRST_SEED = 1
EVAL_FILE = "eval.json"


@dataclass(frozen=True)
class Round:
    name: str
    title: str
    overrides: tuple[str, ...]
    variations: tuple[Variation, ...]
    missions: int
    factor: str              # the key along the plots' x axis
    series: str | None = None  # the key that splits each x position into bars of their own

    @property
    def keys(self) -> frozenset[str]:
        return frozenset(v.key for v in self.variations)


ROUNDS: dict[str, Round] = {r.name: r for r in (
    Round("single-robot", "Round 1: one standard-detection robot under time limits of 3, 5 and 10 min",
          ("mission.robots=1", "mission.limited_detection_share=0", "mission.strategy=d3arc"),
          (Variation.parse("mission.time_limit_s=180,300,600"),), 100, "mission.time_limit_s"),
    Round("cooperation", "Round 2: 1 to 4 robots for 3 min, D3ARC with and without its cooperative mechanisms",
          ("mission.time_limit_s=180", "mission.limited_detection_share=0.5"),
          (Variation.parse("mission.robots=1,2,3,4"), Variation.parse("mission.strategy=d3arc,d3ar")), 100,
          "mission.robots", "mission.strategy"),
    Round("baselines", "Round 3: 3 robots for 3 min, D3ARC against D3AR and CH-RBS",
          ("mission.robots=3", "mission.time_limit_s=180"),
          (Variation.parse("mission.strategy=d3arc,d3ar,ch-rbs"),), 300, "mission.strategy"),
)}


def request(rnd: Round, *, missions: int | None = None, scenario: str | None = None, overrides=(),
            first_seed: int = FIRST_SEED, flavour: str = "px4") -> CampaignRequest:
    """The round's campaign: its fixed overrides, then the user's ``--set`` (which may not touch a
    varied key: the round would no longer be the round), then the varied factor."""
    for override in overrides:
        key = override.split("=", 1)[0].strip()
        if key in rnd.keys:
            raise ConfigError("--set", key, f"the {rnd.name} round varies it; leave it out")
    return CampaignRequest(scenario=scenario, overrides=(*rnd.overrides, *overrides),
                           missions=missions or rnd.missions, variations=rnd.variations, first_seed=first_seed,
                           flavour=flavour)


def strategies(req: CampaignRequest) -> set[str]:
    """The strategies the request's setups run (each setup resolved as its missions will be)."""
    setups = {m.setup for m in plan(req)}
    return {load(req.scenario, [*req.overrides, *(f"{k}={v}" for k, v in s)]).mission.strategy for s in setups}


def network_files(models: Path, used: set[str]) -> list[Path]:
    """The files the strategies in ``used`` load from ``models`` (docs/design.md#baseline-strategies)."""
    files = []
    if any(needs_networks(s) for s in used):
        files += [models / rfnn.FILE_NAMES["rc"], models / rfnn.FILE_NAMES["robot"]]
    if "d3arc" in used:
        files.append(models / rfnn.NORMALISER_FILE)
    return files


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def eval_identity(rnd: Round, models: Path, files: list[Path]) -> dict:
    return {"round": rnd.name, "models": str(models), "networks": {f.name: _sha256(f) for f in files}}


def claim_folder(out: Path, identity: dict) -> None:
    """Write ``eval.json``, or check that the one there names the same round and networks."""
    path = out / EVAL_FILE
    if path.exists():
        stored = json.loads(path.read_text(encoding="utf-8"))
        if stored.get("round") != identity["round"]:
            raise CampaignError(f"{out} holds the {stored.get('round')} round; give another --out")
        if stored.get("networks") != identity["networks"]:
            raise CampaignError(
                f"{out}'s missions ran with other networks than {identity['models']} ({path} has their "
                f"SHA-256); give another --out, or the --models they ran with ({stored.get('models')})")
        return
    out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(identity, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def run_round(rnd: Round, req: CampaignRequest, out: Path, options: Options, *, models: Path,
              stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Run what is left of the round's campaign, then write its report into ``out/report``. Exit
    status as ``launcher.campaign.runner.run``'s; 2 also for missing networks or another round's folder."""
    from .report import write_reports

    stdout, stderr = stdout or sys.stdout, stderr or sys.stderr
    files = network_files(models, strategies(req))
    missing = [f for f in files if not f.is_file()]
    if missing:
        print(f"d3arc eval: the {rnd.name} round needs trained networks, missing: "
              f"{', '.join(map(str, missing))} (train them with `d3arc rfnn train`, or give --models DIR)",
              file=stderr)
        return 2
    # The store refuses a folder made for another request: let it, before eval.json is written there.
    CampaignStore(out).open(req)
    # The look-forward reference changes no mission, but it does change their MLFA.
    reference = models / rfnn.LOOK_FORWARD_FILE
    claim_folder(out, eval_identity(rnd, models, files + ([reference] if files and reference.is_file() else [])))
    # Absolute: a worker's d3arc run need not start where this command did.
    options = dataclasses.replace(options, models=str(models.resolve()) if files else None)
    status = run(req, out, options, stdout=stdout, stderr=stderr)
    if status in (0, 130) and (out / "campaign.jsonl").is_file():
        write_reports([out], out / "report", stdout=stdout)
    return status
