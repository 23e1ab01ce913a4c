"""``flight-sim render`` / ``flight-sim map``: pictures written, bad arguments refused with the valid range."""

import cv2
import pytest

from flight_sim.tools.cli import main


def test_render_writes_the_view(tmp_path, capsys):
    out = tmp_path / "view.png"
    assert main(["render", "--site", "0", "--looking-at", "--distance", "50", "--size", "96", "54",
                 "-o", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (54, 96, 3)
    assert "in view True" in capsys.readouterr().out


def test_render_at_a_pose(tmp_path):
    out = tmp_path / "v.png"
    assert main(["render", "--site", "3", "--at", "265", "265", "30", "--agl", "--yaw", "45", "--tilt", "20",
                 "--size", "64", "36", "-o", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (36, 64, 3)


def test_map_writes_the_map(tmp_path):
    out = tmp_path / "map.png"
    assert main(["map", "--size", "200", "-o", str(out)]) == 0
    assert cv2.imread(str(out)).shape[0] == 200


@pytest.mark.parametrize("args, message", [
    (["--site", "14", "--at", "10", "10", "90", "--yaw", "0", "--tilt", "10"], "valid fire sites are 0..13"),
    (["--site", "1", "--at", "600", "10", "90", "--yaw", "0", "--tilt", "10"], "valid x is 0..530 m"),
    (["--site", "1", "--at", "10", "10", "200", "--yaw", "0", "--tilt", "10"], "valid z is 0..165 m"),
    (["--site", "1", "--at", "10", "10", "150", "--yaw", "0", "--tilt", "95"], "valid tilt is 0..90 deg"),
    (["--site", "1", "--at", "10", "10", "150", "--yaw", "0", "--tilt", "-5"], "valid tilt is 0..90 deg"),
    (["--site", "1", "--base-station", "2", "--at", "10", "10", "150", "--yaw", "0", "--tilt", "5"],
     "valid base-station sites are 0..1"),
    (["--site", "1", "--at", "10", "10", "1", "--yaw", "0", "--tilt", "5"], "below the ground"),
])
def test_render_refuses_out_of_range(tmp_path, capsys, args, message):
    assert main(["render", *args, "--size", "32", "18", "-o", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err
