"""A campaign's output folder, and how it survives being stopped at any instant.

    DIR/campaign.toml         what was asked (a different request in the same folder is refused)
    DIR/campaign.jsonl        one line per finished mission, appended and fsynced as each finishes
    DIR/missions/<id>/        the mission's folder (mission.jsonl, summary.json, scenario.toml, logs/)
    DIR/summary.csv           every mission's latest record, one row each, rewritten as they finish

``campaign.jsonl`` is the campaign's only state. A mission is done when its line is there; one whose
line is missing (it was running when the runner stopped) runs again from its start, into a cleared
folder. A line cut short by a kill is dropped when the folder is opened again. A mission retried
with ``--retry-failed`` appends a new line, and the last line of an id is the one that counts.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

from .plan import CampaignRequest, PlannedMission

# The summary.json fields that go into campaign.jsonl and summary.csv (scalars). ``mlfa`` (the mission's
# look-forward accuracy) is absent or null where the strategy has no networks.
METRICS = ("success", "false_positive", "end_reason", "mission_duration_s", "tufd_s", "mscs", "timesteps",
           "cfa_calls", "computation_time_s", "transmission_time_s", "movement_time_s", "mlfa")


def robot_metrics(summary: dict) -> dict[str, dict]:
    """The record's ``robots``: every number, flag and null of summary.json's ``robots.<i>`` (its times,
    counts, limited-detection flag, look-forward figures), so that the evaluation report needs no
    mission folder; strings (``lost_because``) stay in the folder."""
    return {rid: {k: v for k, v in fields.items() if v is None or isinstance(v, (bool, int, float))}
            for rid, fields in (summary.get("robots") or {}).items()}


class CampaignError(RuntimeError):
    """The output folder cannot hold this campaign (another request, unreadable records)."""


class CampaignStore:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.records_path = self.out / "campaign.jsonl"
        self.request_path = self.out / "campaign.toml"

    def open(self, request: CampaignRequest) -> None:
        """Create the folder for ``request``, or check that the one there was made for it."""
        self.out.mkdir(parents=True, exist_ok=True)
        if self.request_path.exists():
            stored = CampaignRequest.read_toml(self.request_path)
            if stored != request.to_dict():
                raise CampaignError(
                    f"{self.out} holds another campaign ({self.request_path} differs from this command's "
                    f"request); give another --out, or run the command that made it")
        else:
            tmp = self.request_path.with_suffix(".toml.tmp")
            tmp.write_text(request.toml(), encoding="utf-8")
            os.replace(tmp, self.request_path)
        self._drop_torn_tail()

    def _drop_torn_tail(self) -> None:
        # A runner killed while writing leaves a last line without its newline: cut it, so the next
        # line appended starts on a line of its own and every line parses.
        if not self.records_path.exists():
            return
        data = self.records_path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(self.records_path, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def records(self) -> dict[str, dict]:
        """The latest record of every mission id that has one."""
        latest: dict[str, dict] = {}
        if not self.records_path.exists():
            return latest
        with open(self.records_path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                try:
                    rec = json.loads(line)
                    latest[rec["id"]] = rec
                except (json.JSONDecodeError, KeyError, TypeError) as exc:
                    raise CampaignError(f"{self.records_path}:{n}: not a mission record ({exc})") from exc
        return latest

    def mission_dir(self, mission: PlannedMission) -> Path:
        return self.out / "missions" / mission.id

    def clear(self, mission: PlannedMission) -> Path:
        """The mission's folder, emptied of what an interrupted or failed earlier try left there."""
        folder = self.mission_dir(mission)
        if folder.exists():
            shutil.rmtree(folder)
        folder.parent.mkdir(parents=True, exist_ok=True)
        return folder

    def append(self, record: dict) -> None:
        line = json.dumps(record, sort_keys=True, allow_nan=False) + "\n"
        with open(self.records_path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    def write_csv(self, missions: list[PlannedMission], records: dict[str, dict]) -> Path:
        keys = sorted({k for m in missions for k, _ in m.setup})
        path = self.out / "summary.csv"
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["id", "seed", *keys, "status", *METRICS, "wall_s", "host", "error"])
            for m in missions:
                rec = records.get(m.id)
                if rec is None:
                    continue
                setup = dict(m.setup)
                metrics = rec.get("metrics") or {}
                w.writerow([m.id, m.seed, *(setup.get(k, "") for k in keys), rec["status"],
                            *("" if metrics.get(k) is None else metrics[k] for k in METRICS),
                            f"{rec.get('wall_s', 0.0):.2f}", rec.get("host", ""), rec.get("error", "")])
        os.replace(tmp, path)
        return path
