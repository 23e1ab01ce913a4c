"""``uav-agent`` as a process: what it says and returns before anything flies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def agent(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uav_agent", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_help_names_every_option():
    out = agent("--help").stdout
    for option in ("--id", "--autopilot", "--flavour", "--scenario", "--set", "--clock", "--rc-position"):
        assert option in out


def test_robot_index_outside_the_mission_is_a_configuration_error():
    run = agent("--id", "5", "--set", "mission.robots=2")
    assert run.returncode == 1 and "outside 0..1" in run.stderr


def test_bad_override_is_a_configuration_error():
    run = agent("--id", "0", "--set", "mission.altitude_m=-3")
    assert run.returncode == 1 and "mission.altitude_m" in run.stderr


def test_missing_onboard_weights_stop_the_agent_before_it_connects():
    import detectors

    if detectors.weights_path("full").is_file() and detectors.weights_path("quantized").is_file():
        pytest.skip("the trained weights are there")
    # No autopilot on this port: the agent must fail on its weights at once, not after a connect timeout.
    run = agent("--id", "0", "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3 and "weights" in run.stderr


def test_d3arc_strategy_without_trained_networks_refuses_to_start():
    run = agent("--id", "0", "--set", "mission.strategy=d3arc", "--models", "/nonexistent",
                "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3


def test_a_robot_network_of_another_layout_refuses_to_start(tmp_path):
    from d3arc.decision import rfnn

    rfnn.save(rfnn.build(11, [32], 0.1), tmp_path / rfnn.FILE_NAMES["robot"], "robot")
    run = agent("--id", "0", "--set", "mission.strategy=d3ar", "--models", str(tmp_path),
                "--autopilot", "udpin://127.0.0.1:34599", timeout=30.0)
    assert run.returncode == 3
    assert f"{tmp_path}/rfnn-robot.pt is a robot RFNN of 11 inputs and layers [32]" in run.stdout + run.stderr


# The end-to-end start-ups below: a real flight-sim and the agent's own process, on ports of their own.
E2E_BASE, E2E_LISTEN, E2E_ZENOH = 34585, 34625, 37449


def _ardupilot_link_call(port: int, call):
    import asyncio

    from uav_agent.autopilot import open_link

    async def run():
        link = open_link("ardupilot", f"udpin://127.0.0.1:{port}", system_id=1)
        await link.connect()
        try:
            return await call(link)
        finally:
            await link.close()

    return asyncio.run(run())


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_a_vehicle_without_a_gimbal_is_refused_before_arming(tmp_path):
    """Copter SITL has no mount by default (MNT1_TYPE 0): the agent says so in one line and exits 5
    (exits.NO_GIMBAL) with the vehicle on the ground, never armed; it once took off, failed command
    205 and left the vehicle hovering in GUIDED."""
    from comms.session import open_router

    from .agent_simproc import flight_sim

    with flight_sim(tmp_path, "--vehicles", "1", "--flavour", "ardupilot", base_port=E2E_BASE,
                    listen_port=E2E_LISTEN, speed=2.0):
        async def no_mount(link):
            return await link.set_param("MNT1_TYPE", 0)

        assert _ardupilot_link_call(E2E_BASE, no_mount) == 0
        router = open_router(E2E_ZENOH)
        try:
            run = agent("--id", "0", "--flavour", "ardupilot", "--autopilot", f"udpin://127.0.0.1:{E2E_BASE}",
                        "--sysid", "1", "--clock", "wall", "--zenoh-port", str(E2E_ZENOH),
                        "--rc-position", "250,40,12", "-q", timeout=150.0)
        finally:
            router.close()

        async def state(link):
            await link.telemetry(timeout_s=20)
            return link.armed, link.latest().altitude_m

        armed, altitude = _ardupilot_link_call(E2E_BASE, state)
    assert run.returncode == 5, run.stderr[-2000:]
    errors = [line for line in run.stderr.splitlines() if " ERROR uav_agent" in line]
    assert len(errors) == 1 and "no gimbal" in errors[0] and "MNT1_TYPE is 0" in errors[0], run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    assert not armed and altitude < 0.5


@pytest.mark.e2e
@pytest.mark.timeout(180)
def test_no_zenoh_router_ends_in_one_line_and_a_documented_status(tmp_path):
    """No router to reach: exit 3 (exits.FAILURE) with one line naming the router, not a traceback."""
    from .agent_simproc import flight_sim

    with flight_sim(tmp_path, "--vehicles", "1", base_port=E2E_BASE + 1, listen_port=E2E_LISTEN + 1, speed=2.0):
        run = agent("--id", "0", "--autopilot", f"udpin://127.0.0.1:{E2E_BASE + 1}", "--sysid", "1",
                    "--clock", "wall", "--zenoh-port", str(E2E_ZENOH + 1), "-q", timeout=150.0)
    assert run.returncode == 3, run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    errors = [line for line in run.stderr.splitlines() if " ERROR uav_agent" in line]
    assert len(errors) == 1 and "no Zenoh router" in errors[0], run.stderr[-2000:]
