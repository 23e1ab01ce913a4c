"""The import contract of pyproject.toml ([tool.importlinter]): launcher -> roles -> comms, detectors ->
the d3arc library, every arrow pointing down. Checked on the real tree, and shown to catch a wrong one."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("launcher", "flight_sim", "uav_agent", "rc_station", "comms", "detectors", "d3arc")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    # lint-imports reads pyproject.toml in its working directory and puts that directory first on the path.
    return subprocess.run([str(Path(sys.executable).with_name("lint-imports")), "--no-cache"], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_the_layers_contract_holds():
    run = _lint(ROOT)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "1 kept, 0 broken" in run.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "*.pt"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    # The library reaching up into a role: the arrow the contract exists to forbid.
    with open(tmp_path / "d3arc" / "metrics.py", "a") as f:
        f.write("\nimport uav_agent.exits  # noqa: E402,F401\n")
    run = _lint(tmp_path)
    assert run.returncode != 0
    assert "d3arc.metrics -> uav_agent.exits" in run.stdout, run.stdout
