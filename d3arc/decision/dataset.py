"""The warm-up dataset on disk: Parquet shards of (state, action, reward terms) samples, one shard per
mission, with the schema below and each mission's provenance in every row.

    DIR/shards/<mission id>.parquet     one mission's samples (written to a temporary name, then renamed:
                                        a shard is there whole or not at all)
    DIR/normaliser.json                 the reward terms' statistics fitted on the dataset

``load(DIR)`` reads every shard; one that is truncated or corrupt is named in ``Loaded.bad`` and the
rest still loads. Columns (units in each field's metadata):

    mission, seed, robots, strategy, code_version, scenario_sha256     where the row came from
    rc_x_m .. rc_timestep_prev_s, rc_action_dx_m .. rc_action_tilt_deg    the RC network's 13 inputs
    robot_yaw_deg .. robot_timestep_prev_s,
    robot_action_offload, robot_action_full, robot_action_quantized      the robot network's 11 inputs
    eta, constr, time_s, ap                                           the raw reward terms
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .samples import TERM_KEYS, Samples
from .state import ONBOARD_MODELS, RC_ACTION_FIELDS, RC_STATE_FIELDS, ROBOT_STATE_FIELDS

_UNITS = {"x_m": "m", "y_m": "m", "z_m": "m", "dx_m": "m", "dy_m": "m", "dz_m": "m", "yaw_deg": "deg",
          "dyaw_deg": "deg", "tilt_deg": "deg", "distance_to_rc_m": "m", "timestep_prev_s": "s",
          "bandwidth_hz": "Hz", "rate_bps": "bit/s", "cpu_freq_ratio": "1", "eta_prev": "1", "eta": "1",
          "constr": "1", "time_s": "s", "ap": "1", "offload": "flag", "full": "flag", "quantized": "flag"}

RC_COLUMNS = (*(f"rc_{f}" for f in RC_STATE_FIELDS), *(f"rc_action_{f}" for f in RC_ACTION_FIELDS))
ROBOT_COLUMNS = (*(f"robot_{f}" for f in ROBOT_STATE_FIELDS),
                 *(f"robot_action_{f}" for f in ("offload", *ONBOARD_MODELS)))
TERM_COLUMNS = TERM_KEYS
PROVENANCE = (("mission", pa.string()), ("seed", pa.int64()), ("robots", pa.int32()), ("strategy", pa.string()),
              ("code_version", pa.string()), ("scenario_sha256", pa.string()))


def _field(name: str) -> pa.Field:
    base = name
    for prefix in ("rc_action_", "robot_action_", "rc_", "robot_"):
        if name.startswith(prefix):
            base = name[len(prefix):]
            break
    return pa.field(name, pa.float64(), nullable=False, metadata={"unit": _UNITS.get(base, "")})


SCHEMA = pa.schema([pa.field(n, t, nullable=False) for n, t in PROVENANCE]
                   + [_field(n) for n in (*RC_COLUMNS, *ROBOT_COLUMNS, *TERM_COLUMNS)],
                   metadata={"format": "d3arc warm-up samples, version 1"})


@dataclass(frozen=True)
class Provenance:
    mission: str
    seed: int
    robots: int
    strategy: str
    code_version: str
    scenario_sha256: str


def write_shard(folder: Path, name: str, samples: Samples, where: Provenance) -> Path:
    """One mission's samples as ``folder/<name>.parquet``, atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    n = len(samples)
    cols = {k: [getattr(where, k)] * n for k, _ in PROVENANCE}
    for block, names in ((samples.rc, RC_COLUMNS), (samples.robot, ROBOT_COLUMNS), (samples.terms, TERM_COLUMNS)):
        for j, c in enumerate(names):
            cols[c] = np.asarray(block[:, j], dtype=np.float64)
    table = pa.table(cols, schema=SCHEMA)
    path = folder / f"{name}.parquet"
    tmp = folder / f".{name}.parquet.tmp"
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)
    return path


def shard_rows(path: Path) -> int:
    """The sample count of a shard from its footer alone (no data read)."""
    return pq.read_metadata(path).num_rows


@dataclass
class Loaded:
    samples: Samples
    missions: np.ndarray                     # the mission id of every row (for splits by mission)
    table: pa.Table
    bad: list[tuple[Path, str]] = field(default_factory=list)   # shards that could not be read, and why


def load(folder: Path) -> Loaded:
    folder = Path(folder)
    shards = sorted((folder / "shards").glob("*.parquet"))
    tables, bad = [], []
    for path in shards:
        try:
            t = pq.read_table(path)
            if not t.schema.equals(SCHEMA, check_metadata=False):
                raise ValueError("its columns are not the warm-up schema's")
            tables.append(t)
        except (OSError, ValueError, pa.ArrowException) as exc:
            bad.append((path, str(exc)))
    table = pa.concat_tables(tables) if tables else SCHEMA.empty_table()

    def block(names):
        return np.column_stack([table.column(c).to_numpy() for c in names]) if table.num_rows else \
            np.zeros((0, len(names)))
    samples = Samples(block(RC_COLUMNS), block(ROBOT_COLUMNS), block(TERM_COLUMNS))
    return Loaded(samples, table.column("mission").to_numpy(zero_copy_only=False), table, bad)
