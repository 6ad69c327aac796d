"""`ccrrt companion` options and the loop's configuration sections."""

import pytest

from companion.apps.run import build_parser, configure, main
from companion.argv import join_negative_values, parse_lat_lon_alt
from companion.config import ConfigError, load_config


def test_negative_coordinates_are_taken_as_typed():
    argv = join_negative_values(["--goal", "-35.3578,149.1652,30", "--fly"], {"--goal"})
    args = build_parser("ccrrt companion").parse_args(argv)
    assert parse_lat_lon_alt(args.goal) == (-35.3578, 149.1652, 30.0)
    with pytest.raises(ValueError, match="latitude 95"):
        parse_lat_lon_alt("95,1,2")


def test_command_line_overrides_the_config_file(tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text(
        "[planning]\nrisk_delta = 0.1\nprotected_radius_m = 80\n"
        '[loop]\nwait_options_s = [5, 15]\nno_path_action = "rtl"\n'
    )
    args = build_parser("x").parse_args(["--config", str(toml), "--risk", "0.02", "--fly"])
    cfg = configure(args)
    assert cfg.planning.risk_delta == 0.02  # the command line wins
    assert cfg.planning.protected_radius_m == 80.0  # the file's value stays
    assert cfg.loop.wait_options_s == [5.0, 15.0] and cfg.loop.no_path_action == "rtl"
    assert cfg.loop.fly


@pytest.mark.parametrize(
    "text, key",
    [
        ("[loop]\nwait_options_s = [5, -1]\n", r"loop.wait_options_s\[1\]"),
        ("[loop]\nwait_options_s = 5\n", "loop.wait_options_s must be a list"),
        ('[mission]\nfinal_action = "crash"\n', "mission.final_action"),
        ("[planning]\nrisk_delta = 1.5\n", "planning.risk_delta"),
        ("[planning]\ncruise_speed = 3\n", "unknown key 'planning.cruise_speed'"),
    ],
)
def test_bad_configuration_names_the_key(tmp_path, text, key):
    toml = tmp_path / "bad.toml"
    toml.write_text(text)
    with pytest.raises(ConfigError, match=key):
        load_config(toml)


def test_bad_goal_exits_2(capsys):
    assert main(["--connect", "udpout:127.0.0.1:9", "--goal", "1,2"]) == 2
    assert "LAT,LON,ALT" in capsys.readouterr().err


@pytest.mark.parametrize(
    "autopilot, variable",
    [("ardupilot-sitl", "CCRRT_ARDUPILOT_SITL"), ("px4-sitl", "CCRRT_PX4_SITL")],
)
def test_demo_without_the_autopilots_variable_says_so_in_one_line_and_exits_2(
    tmp_path, monkeypatch, capsys, autopilot, variable
):
    from companion.apps.demo import main as demo_main

    monkeypatch.delenv(variable, raising=False)
    status = demo_main(["--autopilot", autopilot, "--headless", "--workdir", str(tmp_path / "w")])
    assert status == 2
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    assert variable in lines[0] and "is not set" in lines[0] and "README.md" in lines[0]
    assert "Traceback" not in out.err and not (tmp_path / "w").exists()  # nothing started
