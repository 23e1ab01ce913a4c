"""Scenario configuration: paper defaults, TOML round trip, overrides, and bad scenarios refused."""

import subprocess
import sys

import pytest

from d3arc.config import Config, ConfigError, dumps, load


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "launcher.cli", *args], capture_output=True, text=True)


def test_defaults_are_the_papers_values():
    c = Config()
    assert c.sensing.camera_fps == 11 and c.sensing.sensing_period_s == 3 and c.sensing.lidar_count == 6
    assert (c.compute.cpu_freq_min_hz, c.compute.cpu_freq_max_hz, c.compute.cpu_cores) == (1.5e9, 3.2e9, 6)
    assert (c.network.tx_power_min_dbm, c.network.tx_power_max_dbm, c.network.target_signal_dbm) == (14, 33, -80)
    assert (c.network.path_loss_exponent, c.network.noise_density_dbm_hz) == (3.8, -158)
    assert c.d3arc.reward_mu == [1, 2, 1, 2] and c.d3arc.candidates == 1000 and c.d3arc.eta_min == 0.75
    assert c.d3arc.decrease_factors == [0.03, 0.10, 0.10]
    # Not the paper's: its 5e-6 does not converge in 2000 epochs here (docs/learning.md).
    assert c.rfnn.rc_layers == [128, 64, 64, 32] and c.rfnn.learning_rate == 3e-4
    assert (c.cv.full_gflops, c.cv.quantized_gflops) == (20.23, 5.05)
    assert c.physical.mass_kg == 1.816 and c.world.fire_height_m == 46


def test_show_round_trips(tmp_path):
    shown = run_cli("config", "show")
    assert shown.returncode == 0, shown.stderr
    path = tmp_path / "resolved.toml"
    path.write_text(shown.stdout)
    assert load(path) == Config()
    again = run_cli("config", "show", str(path))
    assert again.stdout == shown.stdout


def test_show_round_trips_with_overrides(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('[mission]\nrobots = 3\nstrategy = "h-rbs"\n[d3arc]\nreward_mu = [1, 1, 1, 1]\n')
    shown = run_cli("config", "show", str(scenario), "--set", "network.bandwidth_max_hz=2.5e7",
                    "--set", "mission.name=ridge")
    assert shown.returncode == 0, shown.stderr
    resolved = tmp_path / "resolved.toml"
    resolved.write_text(shown.stdout)
    c = load(resolved)
    assert c.mission.robots == 3 and c.mission.strategy == "h-rbs" and c.mission.name == "ridge"
    assert c.network.bandwidth_max_hz == 2.5e7 and c.d3arc.reward_mu == [1.0, 1.0, 1.0, 1.0]
    assert load(resolved) == load(scenario, ["network.bandwidth_max_hz=2.5e7", "mission.name=ridge"])
    bare = tmp_path / "bare.toml"
    bare.write_text(dumps(c, comments=False))
    assert load(bare) == c                            # the form without comments loads back too


@pytest.mark.parametrize("body, key, words", [
    ("[mission]\nrobotz = 2\n", "mission.robotz", "unknown key"),
    ("[missions]\nrobots = 2\n", "missions", "unknown section"),
    ("[mission]\nrobots = \"two\"\n", "mission.robots", "expected an integer"),
    ("[mission]\nrobots = 2.5\n", "mission.robots", "expected an integer"),
    ("[network]\nbandwidth_min_hz = -1.0\n", "network.bandwidth_min_hz", "below the minimum"),
    ("[d3arc]\neta_min = 1.5\n", "d3arc.eta_min", "above the maximum"),
    ("[compute]\ncpu_freq_min_hz = 4e9\n", "compute.cpu_freq_min_hz", "cannot exceed its maximum"),
    ("[network]\nse_min = 5.0\n", "network.se_min", "cannot exceed its maximum"),
    ("[d3arc]\nreward_mu = [1, 2]\n", "d3arc.reward_mu", "expected 4 items"),
    ("[mission]\nstrategy = \"greedy\"\n", "mission.strategy", "not one of"),
    ("[d3arc]\neta_cfa = 0.9\n", "d3arc.eta_cfa", "eta_int < eta_cfa < eta_min"),
    ("[mission\nrobots = 2\n", "", "not valid TOML"),
    ("[world]\norigin_lat_deg = 95.0\n", "world.origin_lat_deg", "above the maximum"),
    ("[world]\norigin_lon_deg = \"east\"\n", "world.origin_lon_deg", "expected"),
])
def test_bad_scenario_names_file_and_key(tmp_path, body, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as err:
        load(path)
    assert err.value.source == str(path) and err.value.key == key and words in err.value.message
    result = run_cli("config", "show", str(path))
    assert result.returncode != 0 and result.stdout == ""
    assert str(path) in result.stderr and key in result.stderr and words in result.stderr


def test_bad_override_names_the_key():
    result = run_cli("config", "show", "--set", "physical.speed_m_s=-3")
    assert result.returncode == 2 and "--set: physical.speed_m_s" in result.stderr
    result = run_cli("config", "show", "--set", "robots=3")
    assert result.returncode == 2 and "section.key=value" in result.stderr


def test_missing_file_is_reported(tmp_path):
    result = run_cli("config", "show", str(tmp_path / "nope.toml"))
    assert result.returncode == 2 and "nope.toml" in result.stderr and "cannot read" in result.stderr
