"""The 360-degree obstacle check: motion toward an obstacle closer than sd_min is suppressed."""

import math

import pytest

from uav_agent.autopilot.types import RangeReading
from uav_agent.obstacle import check_motion

SD_MIN = 2.0


def ring(distances, half_fov=30.0):
    """Six LiDARs 60 degrees apart, sensor 0 on the nose, as the paper's robot."""
    return [RangeReading(i, 60.0 * i, 0.0, half_fov, d) for i, d in enumerate(distances)]


CLEAR = [math.inf] * 6


def test_clear_ring_passes_every_motion():
    for move in [(10, 0, 0), (-3, 4, -2), (0, 0, 5)]:
        result = check_motion(move, 0.0, ring(CLEAR), SD_MIN)
        assert result.allowed == pytest.approx(move)
        assert not result.suppressed and result.blocking == ()


def test_obstacle_ahead_closer_than_sd_min_stops_forward_motion():
    result = check_motion((10.0, 0.0, 0.0), 0.0, ring([1.5] + CLEAR[1:]), SD_MIN)
    assert result.allowed[:2] == pytest.approx((0.0, 0.0))
    assert result.suppressed and result.suppressed_m == pytest.approx(10.0)
    assert [r.sensor_id for r in result.blocking] == [0]


def test_obstacle_at_or_beyond_sd_min_does_not_block():
    for d in (2.0, 2.5, 30.0):
        result = check_motion((10.0, 0.0, 0.0), 0.0, ring([d] + CLEAR[1:]), SD_MIN)
        assert not result.suppressed


def test_motion_away_from_a_close_obstacle_is_kept():
    result = check_motion((-8.0, 0.0, 0.0), 0.0, ring([0.5] + CLEAR[1:]), SD_MIN)
    assert result.allowed == pytest.approx((-8.0, 0.0, 0.0))
    assert result.blocking == ()


def test_vertical_part_survives_a_horizontal_block():
    result = check_motion((5.0, 0.0, -3.0), 0.0, ring([1.0] + CLEAR[1:]), SD_MIN)
    assert result.allowed == pytest.approx((0.0, 0.0, -3.0))


def test_sideways_motion_along_an_obstacle_keeps_the_part_that_moves_away():
    # Obstacle on the nose (north); moving east would graze the sector's east edge (+30 deg):
    # what is left must not approach any direction of that sector.
    result = check_motion((0.0, 10.0, 0.0), 0.0, ring([1.0] + CLEAR[1:]), SD_MIN)
    n, e, _ = result.allowed
    assert result.suppressed
    for a in (-30.0, 0.0, 30.0):
        assert n * math.cos(math.radians(a)) + e * math.sin(math.radians(a)) <= 1e-9
    assert e > 0.0 and math.hypot(n, e) == pytest.approx(10.0 * math.cos(math.radians(30.0)))


def test_body_bearings_turn_with_the_vehicle_yaw():
    # Sensor 1 looks 60 deg right of the nose; with the nose east (yaw 90) it looks south-east (150 deg).
    readings = ring([math.inf, 1.0] + CLEAR[2:])
    toward = (math.cos(math.radians(150.0)) * 10, math.sin(math.radians(150.0)) * 10, 0.0)
    assert check_motion(toward, 90.0, readings, SD_MIN).allowed[:2] == pytest.approx((0.0, 0.0))
    # Nose west (yaw 270): the same sensor looks north-west (330 deg), and that motion leaves it behind.
    assert not check_motion(toward, 270.0, readings, SD_MIN).suppressed


def test_surrounded_robot_cannot_move_horizontally_nor_descend_but_may_climb():
    result = check_motion((3.0, -4.0, -1.0), 17.0, ring([1.0] * 6), SD_MIN)
    assert result.allowed == pytest.approx((0.0, 0.0, -1.0))
    assert check_motion((3.0, -4.0, 1.0), 17.0, ring([1.0] * 6), SD_MIN).allowed == pytest.approx((0.0, 0.0, 0.0))


def test_a_close_obstacle_beside_the_robot_halts_its_descent_not_its_move_away():
    # A crown 1.5 m to the north: going down beside it would close in on it (crowns widen below).
    readings = ring([1.5] + CLEAR[1:])
    down_and_south = (-5.0, 0.0, 4.0)
    result = check_motion(down_and_south, 0.0, readings, SD_MIN)
    assert result.allowed == pytest.approx((-5.0, 0.0, 0.0)) and result.blocking
    assert not check_motion(down_and_south, 0.0, ring(CLEAR), SD_MIN).suppressed


def test_two_adjacent_blocked_sectors_leave_only_motion_away_from_both():
    readings = ring([1.0, 1.0] + CLEAR[2:])  # north and 60 deg
    for bearing in range(0, 360, 15):
        move = (math.cos(math.radians(bearing)) * 5, math.sin(math.radians(bearing)) * 5, 0.0)
        n, e, _ = check_motion(move, 0.0, readings, SD_MIN).allowed
        for a in (-30.0, 0.0, 30.0, 60.0, 90.0):
            assert n * math.cos(math.radians(a)) + e * math.sin(math.radians(a)) <= 1e-9
        # Nearest allowed motion: never longer than the command.
        assert math.hypot(n, e) <= 5.0 + 1e-9


def test_downward_sensor_blocks_descent_only():
    readings = [RangeReading(7, 0.0, -90.0, 15.0, 0.8)]
    assert check_motion((2.0, 1.0, 4.0), 0.0, readings, SD_MIN).allowed == pytest.approx((2.0, 1.0, 0.0))
    assert check_motion((2.0, 1.0, -4.0), 0.0, readings, SD_MIN).allowed == pytest.approx((2.0, 1.0, -4.0))


def test_vertical_readings_have_their_own_safety_distance():
    # In flight the guard grows with the speed toward the obstacle: horizontal speed for the level
    # LiDARs, vertical speed for the downward sensor. A tree top 3 m below, nothing level in range.
    below = RangeReading(6, 0.0, -90.0, 0.03, 3.0)
    ahead = RangeReading(0, 0.0, 0.0, 30.0, 25.0)
    # Flying fast (level guard 6 m) but descending slowly (vertical guard 2.5 m): the descent goes on.
    assert check_motion((5.0, 0.0, 4.0), 0.0, [below, ahead], 6.0, 2.5).allowed == pytest.approx((5.0, 0.0, 4.0))
    # Descending fast (vertical guard 6 m): the descent stops, the level move goes on.
    assert check_motion((5.0, 0.0, 4.0), 0.0, [below, ahead], 2.5, 6.0).allowed == pytest.approx((5.0, 0.0, 0.0))
    # Without its own distance a vertical reading takes sd_min, as before.
    assert check_motion((0.0, 0.0, 4.0), 0.0, [below], 6.0).allowed == pytest.approx((0.0, 0.0, 0.0))


def test_upward_sensor_blocks_climb_only():
    readings = [RangeReading(8, 0.0, 90.0, 15.0, 0.8)]
    assert check_motion((0.0, 0.0, -4.0), 0.0, readings, SD_MIN).allowed == pytest.approx((0.0, 0.0, 0.0))
    assert not check_motion((0.0, 0.0, 4.0), 0.0, readings, SD_MIN).suppressed


def test_nearest_allowed_motion_is_the_cone_projection():
    # A single point-like sensor (no width) ahead: motion north-east keeps exactly its east part.
    readings = [RangeReading(0, 0.0, 0.0, 0.0, 1.0)]
    assert check_motion((3.0, 4.0, 0.0), 0.0, readings, SD_MIN).allowed == pytest.approx((0.0, 4.0, 0.0))


def test_in_flight_guard_counts_the_stopping_distance():
    from uav_agent.motion import _ends_within, stopping_distance_m

    # 5 m/s, braking at 3 m/s^2, acting 0.2 s late: 1 m of reaction and 4.17 m of braking.
    assert stopping_distance_m(5.0, 3.0, 0.2) == pytest.approx(1.0 + 25.0 / 6.0)
    ahead = RangeReading(0, 0.0, 0.0, 30.0, 6.0)
    # A goal 3 m short of the obstacle leaves 3 m >= sd_min: no cut needed, whatever the speed.
    assert not _ends_within(ahead, (3.0, 0.0, 0.0), 0.0, SD_MIN)
    assert _ends_within(ahead, (5.0, 0.0, 0.0), 0.0, SD_MIN)
    # With the nose east the same reading looks east: a move north does not close on it.
    assert not _ends_within(ahead, (20.0, 0.0, 0.0), 90.0, SD_MIN)
    below = RangeReading(9, 0.0, -90.0, 10.0, 5.0)
    assert _ends_within(below, (0.0, 0.0, 4.0), 0.0, SD_MIN) and not _ends_within(below, (0.0, 0.0, -4.0), 0.0, SD_MIN)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t


class _CrashingVehicle:
    """Stands in for motion.Vehicle: a vehicle flying north that disarms on its own at the third sample."""

    tick_s = 0.1

    def __init__(self):
        self.clock, self.samples = _Clock(), 0
        self.link = self

    def sample(self):
        from uav_agent.autopilot import Telemetry

        self.samples += 1
        return Telemetry(100 * self.samples, float(self.samples), 0.0, -20.0, 5.0, 0.0, 0.0, yaw_deg=0.0,
                         armed=self.samples < 3)

    def ranges(self):
        from uav_agent.autopilot import ObstacleRanges
        return ObstacleRanges(0)

    def tick(self):
        self.clock.t += self.tick_s

    def call(self, _request):
        return None

    def set_gimbal(self, *_a, **_k):
        return None

    def set_position_ned(self, *_a):
        return None

    def hold(self):
        return None

    def recent_status(self):
        return " (autopilot said: Crash detected: collision with an obstacle. Motors stopped)"


def test_a_vehicle_that_disarms_in_flight_ends_the_move_with_vehicle_down():
    from uav_agent.autopilot import VehicleDown
    from uav_agent.motion import fly

    with pytest.raises(VehicleDown, match="disarmed in flight.*Crash detected"):
        fly(_CrashingVehicle(), (30.0, 0.0, -20.0), 0.0, 0.0, safety_distance_m=SD_MIN, time_limit_s=30.0)
