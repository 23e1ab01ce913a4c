"""``d3arc eval report``: a round's metrics table, as Markdown and CSV, and its plots.

Everything comes from the folder's ``campaign.jsonl`` (and ``campaign.toml`` / ``eval.json`` where
they are there, for the order of the setups and the round's name), never from the mission folders,
which are not committed: a report can be rebuilt from the committed records alone.

    <out>/<round>.md          the fifteen metrics per setup, mean [95 % interval]
    <out>/<round>.csv         one row per setup: for each metric its value, _lo, _hi and _n columns
    <out>/<round>-metrics.png MSR, MTLR, MD, TUFD, MSCS, FPDs, MLFA against the varied factor
    <out>/<round>-time.png    the time split (movement, computation, transmission) as stacked bars

The metrics themselves: ``launcher.evaluation.metrics`` (and docs/evaluation.md).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from ..campaign.plan import CampaignRequest, Variation
from ..campaign.store import CampaignError, CampaignStore
from .metrics import METRICS, Estimate, setup_metrics
from .rounds import EVAL_FILE, ROUNDS

STRATEGY_LABELS = {"d3arc": "D3ARC", "d3ar": "D3AR", "ch-rbs": "CH-RBS", "h-rbs": "H-RBS", "random": "random"}


@dataclass(frozen=True)
class SetupResult:
    setup: dict[str, str]
    label: str
    ok: int
    failed: int
    metrics: dict[str, Estimate]


@dataclass(frozen=True)
class RoundReport:
    name: str
    title: str
    source: Path
    factor: str | None
    series: str | None
    setups: list[SetupResult]
    overrides: tuple[str, ...] = ()     # the overrides every mission ran with, besides its setup and seed


def value_label(key: str, value: str) -> str:
    """How a value of a varied key reads in a table or on an axis: ``3 min``, ``2 robots``, ``D3ARC``."""
    if key == "mission.time_limit_s":
        return f"{float(value) / 60.0:g} min"
    if key == "mission.robots":
        return f"{value} robot" + ("" if value == "1" else "s")
    if key == "mission.strategy":
        return STRATEGY_LABELS.get(value, value)
    return f"{key.split('.')[-1]}={value}"


def _vary_order(folder: Path) -> dict[str, list[str]]:
    """Each varied key's values in the order the campaign was asked for them (campaign.toml)."""
    path = folder / "campaign.toml"
    try:
        asked = CampaignRequest.read_toml(path).get("vary", [])
    except (OSError, ValueError):
        return {}
    return {v.key: list(v.values) for v in map(Variation.parse, asked)}


def _natural(value: str):
    try:
        return 0, float(value), ""
    except ValueError:
        return 1, 0.0, value


def load_round(folder: Path) -> RoundReport:
    """The metrics of every setup of the campaign in ``folder``."""
    folder = Path(folder)
    store = CampaignStore(folder)
    if not store.records_path.is_file():
        raise CampaignError(f"{folder} has no campaign.jsonl: not a campaign folder")
    records = list(store.records().values())
    name = folder.resolve().name
    try:
        name = json.loads((folder / EVAL_FILE).read_text(encoding="utf-8"))["round"]
    except (OSError, ValueError, KeyError):
        pass
    keys = sorted({k for r in records for k in (r.get("setup") or {})})
    order = _vary_order(folder)
    layout = next((r for r in ROUNDS.values() if r.keys == frozenset(keys)), None)
    if layout is not None:
        factor, series, title = layout.factor, layout.series, layout.title
        order = {**{v.key: list(v.values) for v in layout.variations}, **order}
    else:
        ordered = sorted(keys, key=lambda k: list(order).index(k) if k in order else len(order))
        factor = ordered[0] if ordered else None
        series = ordered[1] if len(ordered) > 1 else None
        title = f"Campaign {name}"
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault(tuple(sorted((r.get("setup") or {}).items())), []).append(r)

    def rank(setup: tuple) -> tuple:
        d = dict(setup)
        # The factor first, then the series, then any other key: the table reads along the x axis.
        priority = [k for k in (factor, series) if k] + [k for k in keys if k not in (factor, series)]
        return tuple((order[k].index(d[k]) if d.get(k) in order.get(k, []) else len(order.get(k, [])),
                      _natural(d.get(k, ""))) for k in priority)

    setups = []
    for setup in sorted(groups, key=rank):
        recs = groups[setup]
        d = dict(setup)
        label = ", ".join(value_label(k, d[k]) for k in [k for k in (factor, series) if k in d]
                          + [k for k in keys if k not in (factor, series) and k in d]) or "(scenario as given)"
        status = Counter(r.get("status") for r in recs)
        setups.append(SetupResult(d, label, status["ok"], status["failed"], setup_metrics(recs)))
    return RoundReport(name, title, folder, factor, series, setups, _common_overrides(records))


def _common_overrides(records: list[dict]) -> tuple[str, ...]:
    """The overrides in force in every record (a later one of a key replacing an earlier), less each
    one's setup and seed: what the round's missions ran with, so a --set that shortened them says so."""
    def in_force(record: dict) -> dict[str, str]:
        skip = {"mission.seed", *(record.get("setup") or {})}
        out: dict[str, str] = {}
        for o in record.get("overrides") or []:
            key = o.split("=", 1)[0].strip()
            if key not in skip:
                out[key] = o
        return out

    each = [in_force(r) for r in records]
    if not each:
        return ()
    return tuple(o for key, o in each[0].items() if all(x.get(key) == o for x in each[1:]))


def _cell(e: Estimate, unit: str) -> str:
    if e.value is None:
        return "n/a"
    digits = 2 if unit == "min" else 1
    return f"{e.value:.{digits}f} [{e.lo:.{digits}f}, {e.hi:.{digits}f}]"


def markdown(report: RoundReport) -> str:
    head = ["metric", *(s.label for s in report.setups)]
    rows = [["missions (failed)", *(f"{s.ok} ({s.failed})" for s in report.setups)]]
    for m in METRICS:
        rows.append([f"{m.label} ({m.unit})", *(_cell(s.metrics[m.key], m.unit) for s in report.setups)])
    lines = [f"## {report.name}: {report.title}", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    if report.overrides:
        lines += ["", "Every mission: " + " ".join(f"`{o}`" for o in report.overrides)]
    lines += ["", f"Mean [95 % interval] over the missions of each setup (bootstrap for means and the median, "
                  f"Wilson for rates); n/a: no mission gives it. From {report.source / 'campaign.jsonl'}; "
                  f"definitions in docs/evaluation.md.", ""]
    return "\n".join(lines)


def _number(v: float | None) -> str:
    return "" if v is None else f"{v:.6g}"


def write_csv(report: RoundReport, path: Path) -> None:
    keys = sorted({k for s in report.setups for k in s.setup})
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow([*keys, "setup", "missions", "failed",
                    *(f"{m.key}{part}" for m in METRICS for part in ("", "_lo", "_hi", "_n"))])
        for s in report.setups:
            cells = []
            for m in METRICS:
                e = s.metrics[m.key]
                cells += [_number(e.value), _number(e.lo), _number(e.hi), e.n]
            w.writerow([*(s.setup.get(k, "") for k in keys), s.label, s.ok, s.failed, *cells])
    os.replace(tmp, path)


def write_reports(folders, out: Path, *, stdout: TextIO | None = None, plots: bool = True) -> list[Path]:
    """One report per campaign folder into ``out``; prints each Markdown table. Two folders of the same
    round are named after their folders as well, so that neither overwrites the other."""
    from .plots import plot_round

    stdout = stdout or sys.stdout
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    reports = [load_round(Path(f)) for f in folders]
    names = Counter(r.name for r in reports)
    written = []
    for r in reports:
        stem = r.name if names[r.name] == 1 else f"{r.name}-{r.source.resolve().name}"
        text = markdown(r)
        (out / f"{stem}.md").write_text(text, encoding="utf-8")
        write_csv(r, out / f"{stem}.csv")
        written += [out / f"{stem}.md", out / f"{stem}.csv"]
        if plots:
            written += plot_round(r, out, stem)
        print(text, file=stdout)
    print(f"report: {', '.join(str(p) for p in written)}", file=stdout)
    return written
