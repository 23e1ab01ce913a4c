"""MAVSDK 4.x's follow_me and log_files plugins against the real ``flight-sim`` process: follow a target
moving north from behind at the configured distance and height, stop into HOLD; list the logs and
download the vehicle's tlog, byte for byte the file on disk, and read it back with pymavlink."""

from __future__ import annotations

import asyncio
import math

import pytest
from pymavlink import mavutil

from .simproc import run_client
from .test_mavsdk import _until

pytest.importorskip("mavsdk")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.follow_me import Config, FollowMeAsync, TargetLocation  # noqa: E402
from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import FlightMode  # noqa: E402

BASE, LISTEN = 28640, 28680
SPEED = 3.0


async def _connect(port: int):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    await m.__aenter__()
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    s = await m.first_autopilot(timeout_s=15.0)
    assert s is not None, "no autopilot"
    return m, s


async def follow_then_hold():
    m, s = await _connect(BASE)
    try:
        tel, act, par, fm = TelemetryAsync(s), ActionAsync(s), ParamAsync(s), FollowMeAsync(s)

        async def healthy():
            h = await tel.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

        await _until("health", healthy, 20)
        await fm.set_config(Config(follow_height_m=12.0, follow_distance_m=10.0, responsiveness=0.1,
                                   altitude_mode=Config.FollowAltitudeMode.CONSTANT, max_tangential_vel_m_s=5.0,
                                   follow_angle_deg=180.0))
        assert abs(await par.get_param_float("FLW_TGT_DST") - 10.0) < 1e-3
        assert abs(await par.get_param_float("FLW_TGT_HT") - 12.0) < 1e-3
        await par.set_param_float("MIS_TAKEOFF_ALT", 12.0)
        await act.arm()
        await act.takeoff()
        await _until("take-off", lambda: _rel_alt_above(tel, 11.0), 40)
        home = await tel.home()
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        dlat = 1 / 111320.0
        await fm.start()
        await _until("follow-me active", fm.is_active, 10)

        # The target walks north at 1.5 m/s of wall time from 15 m north of home.
        loop = asyncio.get_running_loop()
        t0 = loop.time()

        def target_north():
            return 15.0 + 1.5 * (loop.time() - t0)

        async def behind():
            await fm.set_target_location(TargetLocation(lat0 + target_north() * dlat, lon0,
                                                        home.absolute_altitude_m, 0.0, 0.0, 0.0))
            p = await tel.position()
            north = (p.latitude_deg - lat0) / dlat
            east = (p.longitude_deg - lon0) * 111320.0 * math.cos(math.radians(lat0))
            # 180 degrees: 10 m behind (south of) the northbound target, over its track, 12 m up
            return (abs(target_north() - north - 10.0) < 2.5 and abs(east) < 1.5
                    and abs(p.relative_altitude_m - 12.0) < 1.0)

        await _until("10 m behind the moving target", behind, 40, period=0.2)
        await fm.stop()
        await _until("HOLD after stop", lambda: _mode_is(tel, FlightMode.HOLD), 10)
        assert not await fm.is_active()

        async def stopped():
            v = await tel.velocity_ned()
            return math.hypot(v.north_m_s, v.east_m_s) < 0.2

        await _until("stopped", stopped, 20)
        return True
    finally:
        await m.__aexit__(None, None, None)


async def _rel_alt_above(tel, alt):
    return (await tel.position()).relative_altitude_m > alt


async def _mode_is(tel, mode):
    return await tel.flight_mode() == mode


@pytest.mark.e2e
@pytest.mark.timeout(150)
def test_mavsdk_follow_me_keeps_behind_the_target_and_stop_holds(tmp_path):
    assert run_client(tmp_path, follow_then_hold, 130, "--vehicles", "1", "--world", "empty", base_port=BASE,
                      listen_port=LISTEN, speed=SPEED)


async def download_log(out_path):
    m, s = await _connect(BASE + 1)
    try:
        tel, logs = TelemetryAsync(s), LogFilesAsync(s)
        await _until("some telemetry", lambda: _rel_alt_above(tel, -1.0), 20)
        await asyncio.sleep(2.0)
        entries = await logs.get_entries()
        assert len(entries) == 1 and entries[0].id == 0 and entries[0].size_bytes > 1000
        last = None
        async for result, progress in logs.download_log_file(entries[0], str(out_path)):
            last = result
        assert last == LogFilesResult.SUCCESS
        return entries[0].size_bytes
    finally:
        await m.__aexit__(None, None, None)


@pytest.mark.e2e
@pytest.mark.timeout(120)
def test_mavsdk_log_files_downloads_the_tlog_byte_for_byte(tmp_path):
    out = tmp_path / "downloaded.tlog"
    size = run_client(tmp_path, lambda: download_log(out), 100, "--vehicles", "2", "--world", "empty",
                      base_port=BASE, listen_port=LISTEN, speed=SPEED)
    data = out.read_bytes()
    disk = (tmp_path / "tlogs" / "vehicle2.tlog").read_bytes()
    # The listing is a snapshot of the growing tlog: the download is the file's first `size` bytes.
    assert len(data) == size and disk[:size] == data
    mlog = mavutil.mavlink_connection(str(out), dialect="ardupilotmega")
    kinds = set()
    while (msg := mlog.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"} <= kinds and "BAD_DATA" not in kinds
