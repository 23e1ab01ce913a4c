"""The commands (``d3arc``, ``flight-sim``, ``rc-station``, ``uav-agent``, ``uav-camera``) spell the shared options
the same way: ``--scenario FILE`` and ``--set``, ``--zenoh-port``, ``-v``/``-q``; a mission's files go to
``out/<mission>-<seed>/`` by default; the command lines ``d3arc run`` gives its roles are what the
roles' own parsers take; the old spellings still work, hidden from ``--help``."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import pytest

from d3arc.cli_options import log_level, mission_out_dir
from d3arc.config import load
from flight_sim.cli import build_parser as flight_sim_parser
from launcher.cli import build_parser as d3arc_parser
from launcher.roles import role_commands
from rc_station.cli import build_parser as rc_station_parser
from uav_agent.camera.cli import build_parser as uav_camera_parser
from uav_agent.cli import build_parser as uav_agent_parser

ROOT = Path(__file__).resolve().parents[2]

# Each command with the arguments it needs before the shared ones.
COMMANDS = {
    "d3arc": (d3arc_parser, ["run"]),
    "flight-sim": (flight_sim_parser, []),
    "rc-station": (rc_station_parser, []),
    "uav-agent": (uav_agent_parser, ["--id", "0"]),
    "uav-camera": (uav_camera_parser, ["--id", "0", "--source", "0"]),
}


def help_text(module: str, *args: str) -> str:
    """``--help`` of ``python -m module args``, its lines joined (argparse wraps them at any width)."""
    run = subprocess.run([sys.executable, "-m", module, *args, "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    return " ".join(run.stdout.split())


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_takes_the_shared_options(name):
    build, first = COMMANDS[name]
    args = build().parse_args([*first, "--zenoh-port", "7123", "--scenario", "my.toml", "--set", "mission.seed=4",
                               "-v"])
    assert (args.zenoh_port, args.scenario, args.overrides) == (7123, "my.toml", ["mission.seed=4"])
    assert log_level(args) == logging.DEBUG
    assert log_level(build().parse_args([*first, "-q"])) == logging.WARNING
    assert log_level(build().parse_args([*first, "--quiet"])) == logging.WARNING
    assert log_level(build().parse_args([*first, "--verbose"])) == logging.DEBUG
    plain = build().parse_args(first)
    assert log_level(plain) == logging.INFO and plain.zenoh_port is None and plain.scenario is None


@pytest.mark.parametrize("name", COMMANDS)
def test_verbose_and_quiet_exclude_each_other(name, capsys):
    build, first = COMMANDS[name]
    with pytest.raises(SystemExit):
        build().parse_args([*first, "-v", "-q"])
    assert "not allowed with" in capsys.readouterr().err


def test_flight_sim_help_lists_its_tools():
    tools = help_text("flight_sim.cli").split("tools (flight-sim TOOL --help):", 1)[1]
    assert "render render one camera view" in tools and "map draw the top-down map" in tools
    args = flight_sim_parser().parse_args(["map", "-o", "m.png", "--scenario", "s.toml"])
    assert (args.tool, args.output, args.scenario) == ("map", "m.png", "s.toml")
    assert flight_sim_parser().parse_args(["--vehicles", "2"]).tool is None


def test_the_roles_take_the_command_lines_d3arc_run_gives_them(tmp_path):
    cfg = load(None, ["mission.robots=2"])
    ports = {"zenoh": 7001, "base": 21000, "listen": 21002}
    roles = role_commands(cfg, tmp_path / "scenario.toml", tmp_path, ports, models="models", flavour="px4",
                          rc_position=(1.0, 2.0, 3.0), verbose=True)
    parsers = {"flight_sim.cli": flight_sim_parser, "rc_station.cli": rc_station_parser,
               "uav_agent.cli": uav_agent_parser}
    for role in roles:
        assert role.argv[1] == "-m"
        args = parsers[role.argv[2]]().parse_args(role.argv[3:])
        assert args.zenoh_port == 7001 and args.scenario == str(tmp_path / "scenario.toml") and args.verbose
    quiet = role_commands(cfg, tmp_path / "scenario.toml", tmp_path, ports, models="models", flavour="px4",
                          rc_position=(1.0, 2.0, 3.0))
    assert not any("-v" in r.argv for r in quiet)


def test_one_default_output_folder():
    cfg = load(None, ["mission.name=m", "mission.seed=7"])
    assert mission_out_dir(cfg) == Path("out") / "m-7"
    for help_ in (help_text("rc_station.cli"), help_text("flight_sim.cli"), help_text("launcher.cli", "run")):
        assert "(default: out/<mission name>-<seed>)" in help_


def test_the_old_spellings_still_work_hidden_and_deprecated(capsys):
    rc = rc_station_parser()
    assert rc.parse_args(["--port", "7002"]).zenoh_port == 7002
    assert "--zenoh-port" in capsys.readouterr().err
    assert "--port " not in rc.format_help()
    run = d3arc_parser().parse_args(["run", "my.toml", "--set", "mission.robots=2"])
    assert run.scenario == "my.toml" and run.overrides == ["mission.robots=2"]
    assert "--scenario FILE" in capsys.readouterr().err
    show = d3arc_parser().parse_args(["config", "show", "my.toml"])
    assert show.scenario == "my.toml"
    assert flight_sim_parser().parse_args(["render", "--config", "w.toml", "-o", "v.png"]).scenario == "w.toml"
    render_help = help_text("flight_sim.cli", "render")
    assert "--scenario FILE" in render_help and "--config" not in render_help
    assert "SCENARIO" not in help_text("launcher.cli", "run")
