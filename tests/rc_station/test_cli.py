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


def test_a_network_of_another_layout_is_refused_naming_the_file(tmp_path):
    from d3arc.decision import rfnn

    rfnn.save(rfnn.build(13, [16, 8], 0.1), tmp_path / rfnn.FILE_NAMES["rc"], "rc")
    r = rc_station("--set", "mission.strategy=d3ar", "--models", str(tmp_path))
    assert r.returncode == 2, r.stderr
    assert f"{tmp_path}/rfnn-rc.pt is a rc RFNN of 13 inputs and layers [16, 8]" in r.stderr
    assert "[128, 64, 64, 32]" in r.stderr


def test_d3arc_without_the_reward_normaliser_beside_the_networks_is_refused(tmp_path):
    from d3arc.decision import rfnn

    rfnn.save(rfnn.build(13, [128, 64, 64, 32], 0.1), tmp_path / rfnn.FILE_NAMES["rc"], "rc")
    r = rc_station("--set", "mission.strategy=d3arc", "--models", str(tmp_path))
    assert r.returncode == 2 and f"{tmp_path}/reward-normaliser.json" in r.stderr, r.stderr
