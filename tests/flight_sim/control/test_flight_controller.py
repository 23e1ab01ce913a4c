"""Physics + flight control against the issue's figures: hover within 0.3 m; a 20 m step settles
within 1 m in under 10 s of simulated time with no more than 1.5 m overshoot."""

import math

import pytest

from flight_sim.control import ControlLimits, FlightController, Setpoint
from flight_sim.physics import QuadBody, QuadParams

DT = 1.0 / 200.0


def _fly(body, fc, sp, seconds, each=None):
    for i in range(int(round(seconds / DT))):
        body.step(fc.update(DT, body.state, sp, True))
        if each:
            each((i + 1) * DT, body.state)


@pytest.fixture
def hovering():
    p = QuadParams()
    body = QuadBody(p, 100.0, 100.0, 0.0, lambda x, y: 5.0, DT)
    fc = FlightController(p, ControlLimits())
    fc.reset(0.0)
    sp = Setpoint(n=100.0, e=100.0, d=-15.0, yaw=0.0)
    _fly(body, fc, sp, 12.0)
    return body, fc


def test_sits_on_terrain_when_idle():
    p = QuadParams()
    body = QuadBody(p, 50.0, 60.0, 30.0, lambda x, y: 12.5, DT)
    for _ in range(400):
        body.step([p.idle_command] * 4)
    assert body.state.on_ground
    assert abs(body.height_above_ground) < 0.02
    assert math.hypot(body.state.x - 50.0, body.state.y - 60.0) < 0.01
    assert abs(math.degrees(body.state.yaw) % 360 - 30.0) < 0.5


def test_hover_holds_within_0_3_m(hovering):
    body, fc = hovering
    errs = []
    _fly(body, fc, Setpoint(n=100.0, e=100.0, d=-15.0, yaw=0.0), 20.0,
         lambda t, s: errs.append(math.dist((s.x, s.y, s.z), (100.0, 100.0, 15.0))))
    assert max(errs) < 0.3, max(errs)


@pytest.mark.parametrize("dn,de", [(20.0, 0.0), (0.0, -20.0), (14.142, 14.142)])
def test_20_m_step_settles(hovering, dn, de):
    body, fc = hovering
    target = (100.0 + de, 100.0 + dn, 15.0)
    ux, uy = de / 20.0, dn / 20.0
    record = {"settle": None, "over": 0.0, "vmax": 0.0}

    def each(t, s):
        err = math.dist((s.x, s.y, s.z), target)
        if err < 1.0:
            record["settle"] = record["settle"] or t
        else:
            record["settle"] = None
        along = (s.x - 100.0) * ux + (s.y - 100.0) * uy
        record["over"] = max(record["over"], along - 20.0)
        record["vmax"] = max(record["vmax"], math.hypot(s.vx, s.vy))

    _fly(body, fc, Setpoint(n=100.0 + dn, e=100.0 + de, d=-15.0, yaw=0.0), 15.0, each)
    assert record["settle"] is not None and record["settle"] < 10.0, record
    assert record["over"] <= 1.5, record
    assert record["vmax"] < 5.0 * 1.1, record   # the cruise-speed limit holds


def test_limits_speed_tilt_yaw_rate(hovering):
    body, fc = hovering
    fc.limits.xy_speed = 3.0
    seen = {"v": 0.0, "tilt": 0.0, "r": 0.0, "vz": 0.0}

    def each(t, s):
        seen["v"] = max(seen["v"], math.hypot(s.vx, s.vy))
        seen["tilt"] = max(seen["tilt"], math.degrees(math.acos(math.cos(s.roll) * math.cos(s.pitch))))
        seen["r"] = max(seen["r"], abs(math.degrees(s.r)))
        seen["vz"] = max(seen["vz"], s.vz)

    _fly(body, fc, Setpoint(n=160.0, e=100.0, d=-45.0, yaw=math.radians(170.0)), 12.0, each)
    assert seen["v"] < 3.0 * 1.1
    assert seen["tilt"] < 35.0 + 3.0
    assert seen["r"] < 60.0 * 1.15
    assert seen["vz"] < 2.0 * 1.1
    assert abs(math.degrees(body.state.yaw) - 170.0) < 3.0


def test_motor_lag_is_first_order():
    p = QuadParams()
    from flight_sim.physics import Motors
    m = Motors(p)
    m.step(p.motor_tau_up_s, [1.0] * 4)
    assert m.speed[0] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-6)


def test_hover_in_wind_and_gusts_within_0_3_m(hovering):
    """3 m/s of wind building up over 5 s, 0.8 m/s sinusoidal gusts across it: JSBSim's wind acts through
    the airframe's drag, the velocity loop's integrator takes the steady part."""
    body, fc = hovering
    sp = Setpoint(n=100.0, e=100.0, d=-15.0, yaw=0.0)
    errs = []
    for i in range(int(40.0 / DT)):
        t = i * DT
        body.fdm["atmosphere/wind-east-fps"] = (3.0 * min(1.0, t / 5.0) + 0.8 * math.sin(2 * math.pi * t / 4.0)) / 0.3048
        body.fdm["atmosphere/wind-north-fps"] = 0.7 * math.sin(2 * math.pi * t / 7.0) / 0.3048
        body.step(fc.update(DT, body.state, sp, True))
        s = body.state
        errs.append(math.dist((s.x, s.y, s.z), (100.0, 100.0, 15.0)))
    assert max(errs) < 0.3, max(errs)
