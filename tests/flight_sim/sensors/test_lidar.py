"""LiDAR ranges against known geometry."""

import numpy as np
import pytest

from flight_sim.sensors.lidar import Lidar
from flight_sim.world import Tree, World


def tree_world():
    return World.flat(size=(80, 80, 40), trees=[Tree(40, 45, 0, height=16, crown_base=4, crown_radius=3,
                                                     trunk_radius=0.25)])


def test_tree_five_metres_in_front_reads_five_metres():
    w = tree_world()
    lidar = Lidar(w, 6, 40.0)
    # Trunk surface 5 m north of the sensor (trunk centre at 5.25 m).
    r = lidar.ranges((40, 39.75, 2.0), 0.0)
    assert r[0] == pytest.approx(5.0, abs=1e-6)
    assert np.all(r[1:] == 40.0)


def test_sensors_turn_with_the_body():
    lidar = Lidar(tree_world(), 6, 40.0)
    # Facing 120 deg, sensor 4 (120 + 240 = 360) looks north at the trunk.
    r = lidar.ranges((40, 39.75, 2.0), 120.0)
    assert r[4] == pytest.approx(5.0, abs=1e-6) and np.sum(r < 40) == 1
    assert np.allclose(lidar.headings_deg(120.0), [120, 180, 240, 300, 0, 60])


def test_range_limit_and_walls():
    h = np.zeros((81, 81), np.float32)
    h[:, 60:] = 30.0                                  # a cliff face at x = 60 (ramp from 59)
    w = World.flat(size=(80, 80, 40), heights=h)
    r = Lidar(w, 4, 25.0).ranges((40, 40, 5.0), 90.0)  # sensor 0 looks east
    assert r[0] == pytest.approx(19.0 + 5 / 30, abs=0.05)
    assert np.all(r[1:] == 25.0)
    assert Lidar(w, 4, 10.0).ranges((40, 40, 5.0), 90.0)[0] == 10.0


def test_bad_settings_name_the_valid_range():
    with pytest.raises(ValueError, match="valid counts"):
        Lidar(tree_world(), 0, 10)
    with pytest.raises(ValueError, match="above 0 m"):
        Lidar(tree_world(), 6, 0)


def test_a_tree_between_two_sensor_axes_is_seen_by_the_sensor_whose_sector_holds_it():
    """Six single beams left 55-degree gaps: a trunk 20 degrees off the nose went unseen until the
    vehicle was in it. Each LiDAR now reads the nearest thing in its 60-degree sector."""
    import math

    from flight_sim.sensors.lidar import SCAN_BINS, sensor_of_rays

    w = tree_world()
    bearing = math.radians(20.0)
    origin = (40 - 5.25 * math.sin(bearing), 45 - 5.25 * math.cos(bearing), 2.0)
    r = Lidar(w, 6, 40.0).ranges(origin, 0.0)
    assert r[0] == pytest.approx(5.0, abs=0.05) and np.all(r[1:] == 40.0)
    # Every ray belongs to exactly one sensor, each sensor to an equal share.
    assert np.bincount(sensor_of_rays(6), minlength=6).tolist() == [SCAN_BINS // 6] * 6
