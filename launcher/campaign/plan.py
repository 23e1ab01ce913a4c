"""What a campaign asks for, and the missions that follow from it.

The missions are the cross product of the variations (any configuration key, each with its values)
with M seeds each: seeds ``first_seed .. first_seed + M - 1``, the same for every setup, so that the
setups of a comparison meet the same fire sites, base-station sites and limited-detection robots
(each drawn from the mission seed, as the configuration's ``-1`` defaults say).
"""

from __future__ import annotations

import hashlib
import itertools
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from d3arc.config import ConfigError, load
from d3arc.config.loader import parse_override

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


@dataclass(frozen=True)
class Variation:
    """One configuration key and the values a campaign runs it at (``--vary mission.robots=1,2,3``)."""

    key: str
    values: tuple[str, ...]

    @classmethod
    def parse(cls, text: str) -> "Variation":
        if "=" not in text:
            raise ConfigError("--vary", text, "expected section.key=V1,V2,...")
        key, raw = text.split("=", 1)
        values = tuple(v.strip() for v in raw.split(",") if v.strip())
        if not values:
            raise ConfigError("--vary", key.strip(), "no values given")
        if len(set(values)) != len(values):
            raise ConfigError("--vary", key.strip(), f"a value appears twice in {raw!r}")
        # parse_override checks the key's shape; load() in plan() checks the values themselves.
        section, name, _ = parse_override(f"{key.strip()}={values[0]}")
        return cls(f"{section}.{name}", values)

    def text(self) -> str:
        return f"{self.key}={','.join(self.values)}"


@dataclass(frozen=True)
class CampaignRequest:
    """Everything that decides which missions a campaign holds; stored as ``DIR/campaign.toml`` and
    compared when the same folder is run again."""

    scenario: str | None = None
    overrides: tuple[str, ...] = ()
    missions: int = 1
    variations: tuple[Variation, ...] = ()
    first_seed: int = 0
    flavour: str = "px4"

    def __post_init__(self):
        if self.missions < 1:
            raise ConfigError("--missions", "", f"expected at least 1 mission per setup, got {self.missions}")
        if self.first_seed < 0:
            raise ConfigError("--first-seed", "", f"seeds are non-negative, got {self.first_seed}")
        keys = [v.key for v in self.variations]
        if len(set(keys)) != len(keys):
            raise ConfigError("--vary", "", f"a key is varied twice: {', '.join(keys)}")
        if "mission.seed" in keys:
            raise ConfigError("--vary", "mission.seed", "seeds come from --first-seed and --missions")

    def to_dict(self) -> dict:
        d = {"missions": self.missions, "first_seed": self.first_seed, "flavour": self.flavour,
             "overrides": list(self.overrides), "vary": [v.text() for v in self.variations]}
        if self.scenario is not None:
            # The scenario's text, not only its path: a changed file is a different campaign.
            d["scenario"] = {"path": self.scenario, "text": Path(self.scenario).read_text(encoding="utf-8")}
        return d

    def toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    @staticmethod
    def read_toml(path: Path) -> dict:
        return tomllib.loads(path.read_text(encoding="utf-8"))

    def token(self) -> str:
        """A short name of this request, for a default output folder the same command finds again."""
        return hashlib.sha256(self.toml().encode()).hexdigest()[:8]


@dataclass(frozen=True)
class PlannedMission:
    """One mission of a campaign: its setup (one value per variation) and its seed."""

    id: str
    seed: int
    setup: tuple[tuple[str, str], ...] = field(default=())

    def overrides(self, request: CampaignRequest) -> list[str]:
        return [*request.overrides, *(f"{k}={v}" for k, v in self.setup), f"mission.seed={self.seed}"]

    def setup_text(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.setup) or "(scenario as given)"


def mission_id(setup: tuple[tuple[str, str], ...], seed: int) -> str:
    """A folder name that says what the mission is: ``robots-2_strategy-random_s0003``."""
    parts = [f"{k.split('.')[-1]}-{_UNSAFE.sub('_', v)}" for k, v in setup]
    return "_".join([*parts, f"s{seed:04d}"])


def plan(request: CampaignRequest) -> list[PlannedMission]:
    """Every mission of the campaign, setups in the order the variations were given. Each setup is
    loaded once, so a bad key or value fails here, before anything runs, naming the setup."""
    grids = [[(v.key, value) for value in v.values] for v in request.variations]
    missions = []
    for setup in itertools.product(*grids):
        setup = tuple(setup)
        try:
            load(request.scenario, [*request.overrides, *(f"{k}={v}" for k, v in setup)])
        except ConfigError as exc:
            where = " ".join(f"{k}={v}" for k, v in setup)
            source = "--vary" if exc.key in dict(setup) else exc.source
            raise ConfigError(source, exc.key, f"{exc.message} (in the setup {where})" if where
                              else exc.message) from exc
        for seed in range(request.first_seed, request.first_seed + request.missions):
            missions.append(PlannedMission(mission_id(setup, seed), seed, setup))
    return missions
