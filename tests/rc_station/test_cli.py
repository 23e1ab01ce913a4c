"""rc-station refuses, with a message naming what is missing, to start a mission it cannot run."""

import subprocess
import sys


def rc_station(*args):
    return subprocess.run([sys.executable, "-m", "rc_station.cli", *args], capture_output=True, text=True, timeout=60)


def test_learning_strategy_without_networks_names_the_file(tmp_path):
    r = rc_station("--set", "mission.strategy=d3ar", "--models", str(tmp_path))
    assert r.returncode == 2 and f"{tmp_path}/rfnn-rc.pt" in r.stderr and "ch-rbs" in r.stderr


def test_bad_scenario_is_refused():
    r = rc_station("--set", "mission.robots=99")
    assert r.returncode == 2 and "mission.robots" in r.stderr
