"""mission.jsonl: one JSON object per line, simulated-time data only, so the same scenario and seed give a
byte-identical file (keys sorted, floats as Python's shortest round-trip repr, no wall-clock values)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _finite(value):
    """JSON has no inf/nan: an unreachable link's infinite time is written as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def encode(record: dict) -> str:
    return json.dumps(_finite(json.loads(json.dumps(record, default=_plain))), sort_keys=True,
                      separators=(",", ":"), allow_nan=False)


class MissionLog:
    """Appends records to ``path`` (flushed per line, so a crash leaves every line before it) and keeps
    them for the summary."""

    def __init__(self, path: str | Path | None):
        self.records: list[dict] = []
        self._file = None
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "w", encoding="utf-8")

    def __call__(self, record: dict) -> None:
        line = encode(record)
        self.records.append(json.loads(line))
        if self._file is not None:
            self._file.write(line + "\n")
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
