"""``d3arc eval report`` on a synthetic campaign folder: the Markdown table, the CSV with the fifteen
metric columns and their intervals, the plots, from campaign.jsonl alone."""

from __future__ import annotations

import csv

import pytest
from PIL import Image

from launcher.cli import main
from launcher.evaluation.metrics import METRICS

from .test_metrics import CH_RBS_EXPECTED, D3ARC_EXPECTED


def test_the_report_writes_the_table_the_csv_and_the_plots(synthetic_campaign, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["eval", "report", str(synthetic_campaign), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    # The folder has no eval.json: it is named after itself, laid out as the baselines round.
    rows = list(csv.DictReader((out / "campaign.csv").open()))
    assert [r["mission.strategy"] for r in rows] == ["d3arc", "ch-rbs"]   # campaign.toml's order
    assert [(r["missions"], r["failed"]) for r in rows] == [("4", "1"), ("2", "0")]
    columns = rows[0].keys()
    for m in METRICS:
        assert {m.key, f"{m.key}_lo", f"{m.key}_hi", f"{m.key}_n"} <= columns
    for row, expected in zip(rows, (D3ARC_EXPECTED, CH_RBS_EXPECTED)):
        for key, value in expected.items():
            if value is None:
                assert row[key] == "" and row[f"{key}_n"] == "0"
            else:
                assert float(row[key]) == pytest.approx(value, rel=1e-5), key
    table = (out / "campaign.md").read_text()
    assert table in printed
    assert "| metric | D3ARC | CH-RBS |" in table
    assert "| MSR (%) | 25.0 [4.6, 69.9] | 50.0 [" in table
    assert "| MLFA (%) | 70.0 [" in table and "| n/a |" in table
    assert "| missions (failed) | 4 (1) | 2 (0) |" in table
    for name in ("campaign-metrics.png", "campaign-time.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 400 and im.size[1] > 300
            # Bars were drawn: far more than a blank figure's few colours.
            assert len(im.convert("RGB").getcolors(1 << 20)) > 50


def test_an_eval_folder_is_named_by_its_round_and_two_of_a_round_do_not_overwrite(synthetic_campaign, tmp_path):
    import shutil

    (synthetic_campaign / "eval.json").write_text('{"round": "baselines"}')
    other = tmp_path / "again"
    shutil.copytree(synthetic_campaign, other)
    out = tmp_path / "report"
    assert main(["eval", "report", str(synthetic_campaign), str(other), "--out", str(out), "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["baselines-again.csv", "baselines-again.md",
                                                    "baselines-campaign.csv", "baselines-campaign.md"]
    assert "Round 3" in (out / "baselines-again.md").read_text()


def test_a_folder_without_records_is_refused(tmp_path, capsys):
    assert main(["eval", "report", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no campaign.jsonl" in capsys.readouterr().err
