"""``d3arc eval`` end to end: the baselines round as a real campaign (Dask on loopback, every mission
the full stack) with tiny networks trained here, its report from the records, and a replay of one of
its missions."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from d3arc.config import load as load_config
from d3arc.decision.dataset import Provenance, write_shard
from d3arc.decision.samples import Samples
from launcher.evaluation.metrics import METRICS
from launcher.rfnn_training import train

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
# Short missions, and fewer candidates per decision, so that six 3-robot missions take minutes.
TINY = ["--set", "mission.time_limit_s=20", "--set", "d3arc.candidates=50"]


@pytest.fixture(scope="module")
def tiny_networks(tmp_path_factory) -> Path:
    """Both RFNNs, the normaliser and the look-forward reference, trained for a few epochs on a
    synthetic warm-up dataset: what d3arc and d3ar load, not what they would learn."""
    data, models = tmp_path_factory.mktemp("warmup"), tmp_path_factory.mktemp("models")
    g = np.random.default_rng(11)
    for m in range(20):
        rc = g.normal(size=(20, 13))
        terms = np.column_stack([g.random(20), np.abs(rc[:, 1]), 5.0 + rc[:, 2], g.random(20)])
        write_shard(data / "shards", f"m{m:02d}", Samples(rc, rc[:, :11].copy(), terms),
                    Provenance(f"m{m:02d}", m, 3, "random", "test", "0"))
    train(load_config(None), data, models, lr=1e-3, epochs=3, progress=False)
    return models


def eval_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "launcher.cli", "eval", *args]


@pytest.fixture(scope="module")
def baselines_round(tmp_path_factory, tiny_networks, stub_env):
    out = tmp_path_factory.mktemp("eval") / "baselines"
    args = ["baselines", "--missions", "2", "--workers", "2", "--out", str(out), "--models", str(tiny_networks),
            "-q", *TINY]
    run = subprocess.run(eval_cmd(*args), cwd=ROOT, env={**os.environ, **stub_env}, capture_output=True, text=True,
                         timeout=900)
    return out, args, run


def test_the_baselines_round_runs_and_reports_the_fifteen_metrics(baselines_round):
    out, _, run = baselines_round
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    records = [json.loads(x) for x in (out / "campaign.jsonl").read_text().splitlines()]
    assert sorted(r["id"] for r in records) == [f"strategy-{s}_s000{i}" for s in ("ch-rbs", "d3ar", "d3arc")
                                                for i in (1, 2)]
    assert all(r["status"] == "ok" for r in records), [r.get("error") for r in records]
    assert json.loads((out / "eval.json").read_text())["round"] == "baselines"
    rows = list(csv.DictReader((out / "report" / "baselines.csv").open()))
    assert [r["mission.strategy"] for r in rows] == ["d3arc", "d3ar", "ch-rbs"]
    for m in METRICS:
        assert m.key in rows[0], m.key
    # The report's figures are the missions' own summaries, carried by their records.
    for row in rows:
        summaries = [json.loads((out / "missions" / f"strategy-{row['mission.strategy']}_s000{i}" / "summary.json")
                                .read_text()) for i in (1, 2)]
        assert row["missions"] == "2" and row["failed"] == "0"
        durations = [s["mission_duration_s"] for s in summaries]
        assert float(row["md_avg_min"]) == pytest.approx(np.mean(durations) / 60, rel=1e-5)
        busy = [(s["movement_time_s"] + s["computation_time_s"] + s["transmission_time_s"]) / 3 for s in summaries]
        assert float(row["total_time_min"]) == pytest.approx(np.mean(busy) / 60, rel=1e-5)
        valid = [s["success"] and not s["false_positive"] for s in summaries]
        assert float(row["msr_pct"]) == pytest.approx(100.0 * np.mean(valid))
        lfa = [s.get("mlfa") for s in summaries if s.get("mlfa") is not None]
        assert int(row["mlfa_pct_n"]) == len(lfa)
        if lfa:
            assert float(row["mlfa_pct"]) == pytest.approx(np.mean(lfa), rel=1e-5)
    ch_rbs = rows[2]
    assert ch_rbs["mlfa_pct"] == "" and ch_rbs["mlfa_pct_n"] == "0"     # no networks, no look-forward accuracy
    assert "| MSR (%) |" in run.stdout
    for name in ("baselines.md", "baselines-metrics.png", "baselines-time.png"):
        assert (out / "report" / name).stat().st_size > 0


def test_the_report_is_rebuilt_from_the_records_alone(baselines_round, tmp_path):
    out, _, run = baselines_round
    assert run.returncode == 0
    bare = tmp_path / "committed"
    bare.mkdir()
    for name in ("campaign.jsonl", "campaign.toml", "eval.json"):
        (bare / name).write_bytes((out / name).read_bytes())
    again = subprocess.run(eval_cmd("report", str(bare), "--out", str(tmp_path / "report")), cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "report" / "baselines.csv").read_text() == (out / "report" / "baselines.csv").read_text()


def test_the_round_goes_on_where_it_stopped(baselines_round, stub_env):
    out, args, run = baselines_round
    assert run.returncode == 0
    again = subprocess.run(eval_cmd(*args), cwd=ROOT, env={**os.environ, **stub_env}, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0 and "6 already recorded, 0 to run" in again.stderr, again.stderr


def test_a_mission_of_the_round_replays_as_a_gif(baselines_round, tmp_path):
    out, _, run = baselines_round
    assert run.returncode == 0
    gif = tmp_path / "m.gif"
    replay = subprocess.run([sys.executable, "-m", "launcher.cli", "replay", str(out / "missions" / "strategy-d3arc_s0001"),
                             "-o", str(gif), "--frames", "15", "--size", "240"], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    with Image.open(gif) as im:
        assert im.n_frames >= 2
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and first[:, :240].std() > 10
    assert not np.array_equal(first, last)          # the clock, the robots and their tracks moved on
