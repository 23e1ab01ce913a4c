"""The link budget against values worked out by hand from the appendix formulas (not by the module)."""

import json
import math
import subprocess
import sys

import pytest

from d3arc.channel import ChannelModel, window_bits
from d3arc.config import Config

C = 299_792_458.0
B = 22.5e6  # the CLI's default: mid-range of [15, 30] MHz


def by_hand(d, b=B, x=0.0):
    """The appendix with the power-control reading, written out with the paper's numbers."""
    l0 = 20 * math.log10(1.0) + 20 * math.log10(2.4e9) + 20 * math.log10(4 * math.pi / C)
    pl = l0 + 10 * 3.8 * math.log10(d / 1.0)
    p = min(max(-80.0 + pl + x, 14.0), 33.0)
    pr = p - pl - x
    snr_db = pr - (-158.0 + 10 * math.log10(b))
    se = min(max(math.log2(1 + 10 ** (snr_db / 10)), 0.12), 4.0)
    rate = b * se
    return dict(path_loss_db=pl, tx_power_dbm=p, rx_power_dbm=pr, snr_db=snr_db, spectral_efficiency=se,
                rate_bps=rate, window_transmission_s=33 * 519_000 * 8 / rate)


def test_reference_loss_is_free_space_at_one_metre():
    l0 = 20 * math.log10(2.4e9) + 20 * math.log10(4 * math.pi / C)
    assert l0 == pytest.approx(40.05, abs=0.01)
    assert ChannelModel().budget(1.0).path_loss_db == pytest.approx(l0, abs=1e-9)


@pytest.mark.parametrize("d, regime", [(18, "power floor 14 dBm"), (100, "power ceiling 33 dBm"),
                                       (275, "spectral efficiency floor 0.12")])
def test_budget_matches_hand_computation(d, regime):
    got = ChannelModel().budget(d, B, 0.0).to_dict()
    want = by_hand(d)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-9), (d, regime, k)


def test_hand_values_are_the_expected_regimes():
    # Rounded numbers quoted in the README; they pin the regimes, not only the code.
    at18, at100, at275 = by_hand(18), by_hand(100), by_hand(275)
    assert at18["tx_power_dbm"] == 14 and at18["rate_bps"] == pytest.approx(82.8e6, rel=1e-3)
    assert at100["tx_power_dbm"] == 33 and at100["window_transmission_s"] == pytest.approx(4.847, rel=1e-3)
    assert at275["spectral_efficiency"] == 0.12 and at275["rate_bps"] == pytest.approx(2.7e6)
    assert at275["window_transmission_s"] == pytest.approx(50.747, rel=1e-4)


def test_power_control_absorbs_shadowing_in_range():
    # At 50 m the power is inside [14, 33]: the receiver sees tp whatever the shadowing.
    m = ChannelModel()
    for x in (-3.0, 0.0, 6.0):
        b = m.budget(50.0, B, x)
        assert b.rx_power_dbm == pytest.approx(-80.0)
        assert b.rate_bps == pytest.approx(by_hand(50, B, x)["rate_bps"])
    # Past the ceiling the shadowing lowers the rate.
    assert m.budget(100.0, B, 6.0).rate_bps < m.budget(100.0, B, 0.0).rate_bps


def test_draws_are_seeded_per_robot_and_timestep():
    cfg = Config()
    a, b = ChannelModel.from_config(cfg), ChannelModel.from_config(cfg)
    assert a.draw(1, 7) == b.draw(1, 7)
    draws = [a.draw(r, k) for r in range(4) for k in range(200)]
    assert len({d.bandwidth_hz for d in draws}) == len(draws)
    assert all(15e6 <= d.bandwidth_hz <= 30e6 for d in draws)
    sd = math.sqrt(sum(d.shadowing_db ** 2 for d in draws) / len(draws))
    assert 7.0 < sd < 9.0
    assert ChannelModel(seed=2).draw(1, 7) != a.draw(1, 7)


def test_window_is_33_frames_of_519_kb():
    assert window_bits(Config().sensing) == 33 * 519_000 * 8


def test_cli_json():
    out = subprocess.run([sys.executable, "-m", "d3arc.channel", "--distance", "100", "--json"],
                         capture_output=True, text=True, check=True).stdout
    got = json.loads(out)
    for k, v in by_hand(100).items():
        assert got[k] == pytest.approx(v, rel=1e-9)
    out = subprocess.run([sys.executable, "-m", "d3arc.channel", "--distance", "60", "--bandwidth", "15e6",
                          "--shadowing", "4", "--json"], capture_output=True, text=True, check=True).stdout
    assert json.loads(out)["rate_bps"] == pytest.approx(by_hand(60, 15e6, 4)["rate_bps"])


def test_cli_plot(tmp_path):
    png = tmp_path / "rate.png"
    subprocess.run([sys.executable, "-m", "d3arc.channel", "--plot", str(png)], check=True, capture_output=True)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
