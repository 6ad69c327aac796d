"""Configuration: TOML sections, defaults, and errors that name the bad key."""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing

import pytest

from companion.config import CompanionConfig, ConfigError, load_config, spec_of, validate


def write(tmp_path, text: str):
    path = tmp_path / "ccrrt.toml"
    path.write_text(text)
    return path


def test_no_file_gives_defaults():
    cfg = load_config(None)
    assert isinstance(cfg, CompanionConfig)
    assert cfg.link.compid == 191
    assert cfg.link.streams_hz["ADSB_VEHICLE"] > 0


def test_sections_are_read_and_partial_tables_merge(tmp_path):
    cfg = load_config(
        write(
            tmp_path,
            """
[link]
connect = "tcp:127.0.0.1:5760"
target_system = 3
[link.streams_hz]
MISSION_CURRENT = 2
[intake]
reference = "-35.36,149.16,584"
[intake.adsb_noise.14]
pos_sigma_m = 4.0
[intake.adsb_noise.9]
vel_sigma_mps = 3
[tracking]
accel_psd_m2ps3 = 2
max_tracks = 10
""",
        )
    )
    assert cfg.link.connect == "tcp:127.0.0.1:5760" and cfg.link.target_system == 3
    assert cfg.link.streams_hz["MISSION_CURRENT"] == 2.0
    assert cfg.link.streams_hz["ADSB_VEHICLE"] == 10.0  # defaults kept alongside
    assert cfg.intake.noise_for_emitter(14).pos_sigma_m == 4.0
    assert cfg.intake.noise_for_emitter(14).alt_sigma_m == 10.0  # the rest of the entry kept
    assert cfg.intake.noise_for_emitter(9).vel_sigma_mps == 3.0
    assert cfg.intake.noise_for_emitter(3) == cfg.intake.adsb_noise["default"]
    assert cfg.tracking.accel_psd_m2ps3 == 2.0 and isinstance(cfg.tracking.accel_psd_m2ps3, float)
    assert cfg.tracking.max_tracks == 10


@pytest.mark.parametrize(
    "text, words",
    [
        ("[tracking]\nmax_trakcs = 3\n", "tracking.max_trakcs"),
        ("[trackng]\nmax_tracks = 3\n", "trackng"),
        ("[tracking]\nmax_tracks = 2.5\n", "tracking.max_tracks must be an integer"),
        ("[intake]\naccept_simulated = 1\n", "intake.accept_simulated must be true or false"),
        ("[intake.adsb_noise.14]\npos_sigma = 1.0\n", "pos_sigma"),
        ("[link]\nconnect = 5\n", "link.connect must be a string"),
        ("[link\n", "not valid TOML"),
        ("[tracking]\nmax_tracks = 0\n", "tracking.max_tracks must be > 0"),
        ("[intake.adsb_noise.14]\npos_sigma_m = -1.0\n", "intake.adsb_noise.14.pos_sigma_m"),
        ("[tracking]\nset_aside_prob = 1.5\n", "tracking.set_aside_prob"),
        ("[link.streams_hz]\nADSB_VEHICLE = -2\n", "link.streams_hz.ADSB_VEHICLE"),
        ("[tracking]\nhover_prob = 1.0\n", "tracking.hover_prob must be in"),
        (
            "[tracking.manoeuvre.7]\nsigma_mps = 3.0\n",
            "must be at most sigma_mps",
        ),
        (
            "[tracking.manoeuvre.14]\nhover_sigma_mps = 1.0\n",
            "tracking.manoeuvre.14.full_speed_mps must be > 0 with hover_sigma_mps",
        ),
        ('[planning]\nrisk_model = "disk"\n', "planning.risk_model must be one of"),
        (
            '[planning]\nrisk_model = "halfplane"\nrisk_delta = 0.6\n',
            "risk_delta must be below 0.5",
        ),
    ],
)
def test_errors_name_the_key(tmp_path, text, words):
    with pytest.raises(ConfigError, match=words.replace(".", r"\.")):
        load_config(write(tmp_path, text))


def test_a_partial_manoeuvre_table_keeps_the_speed_dependence_it_does_not_name(tmp_path):
    cfg = load_config(write(tmp_path, "[tracking.manoeuvre.7]\nsigma_mps = 20.0\n"))
    heli = cfg.tracking.manoeuvre["7"]
    assert (heli.sigma_mps, heli.hover_sigma_mps, heli.full_speed_mps) == (20.0, 4.0, 90.0)
    assert heli.steady_sigma_mps == 15.0
    # A kept value that the new one contradicts is named, not silently dropped.
    with pytest.raises(ConfigError, match=r"tracking\.manoeuvre\.7\.steady_sigma_mps"):
        load_config(write(tmp_path, "[tracking.manoeuvre.7]\nsigma_mps = 12.0\n"))
    uav = load_config(write(tmp_path, "[tracking.manoeuvre.14]\ntau_s = 5.0\n"))
    assert uav.tracking.manoeuvre["14"].hover_sigma_mps is None


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.toml"):
        load_config(tmp_path / "nope.toml")


_UNIT_SUFFIXES = ("_m", "_s", "_hz", "_mps", "_mps2", "_m2ps3")


def _declared_keys(cls: type, prefix: str = "") -> list[tuple[str, type, object]]:
    """(key, scalar type, Spec or None) of every scalar key under a config dataclass, with
    table entries as ``<kind>`` and list elements as ``[i]``."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, key = hints[f.name], f"{prefix}{f.name}"
        if typing.get_origin(tp) in (types.UnionType, typing.Union):
            (tp,) = [a for a in typing.get_args(tp) if a is not type(None)]
        if typing.get_origin(tp) is dict:
            tp, key = typing.get_args(tp)[1], f"{key}.<kind>"
        elif typing.get_origin(tp) is list:
            tp, key = typing.get_args(tp)[0], f"{key}[i]"
        if dataclasses.is_dataclass(tp):
            out += _declared_keys(tp, f"{key}.")
        else:
            out.append((key, tp, spec_of(f)))
    return out


def test_every_numeric_key_declares_its_bounds_and_its_unit():
    keys = _declared_keys(CompanionConfig)
    numeric = [(k, tp, spec) for k, tp, spec in keys if tp in (int, float)]
    assert {  # the walk reaches nested sections, per-kind tables, lists and optional keys
        "intake.mavlink_noise.vel_sigma_mps",
        "intake.adsb_noise.<kind>.pos_sigma_m",
        "tracking.manoeuvre.<kind>.hover_sigma_mps",
        "link.streams_hz.<kind>",
        "loop.wait_options_s[i]",
        "loop.max_duration_s",
    } <= {k for k, _, _ in numeric}
    unbounded = [k for k, _, spec in numeric if spec is None or not spec.bounded]
    assert unbounded == []
    # A float whose name carries no unit says what it is measured in.
    unitless = [
        k
        for k, tp, spec in numeric
        if tp is float and not k.split(".")[-1].removesuffix("[i]").endswith(_UNIT_SUFFIXES)
        and not (k.endswith("<kind>") and k.split(".")[-2].endswith(_UNIT_SUFFIXES))
        and spec.unit is None
    ]  # fmt: skip
    assert unitless == []


@pytest.mark.parametrize(
    "text, words",
    [
        # Keys that no range table checked before their bounds were declared beside them.
        ("[link]\nbaud = 0\n", "link.baud must be > 0, got 0"),
        ("[link]\nsysid = 0\n", "link.sysid must be in [1, 255], got 0"),
        ("[link]\ncompid = 256\n", "link.compid must be in [1, 255], got 256"),
        ("[link]\ntarget_system = 300\n", "link.target_system must be in [1, 255]"),
        ("[link]\nsigning_link_id = -1\n", "link.signing_link_id must be in [0, 255]"),
        ("[intake]\nmin_alt_m = -2000.0\n", "intake.min_alt_m must be >= -1000, got -2000.0"),
        ("[intake]\nmax_alt_m = -1.0\n", "intake.max_alt_m must be > 0"),
        ("[intake]\nownship_icao = 16777216\n", "intake.ownship_icao must be in [1, 16777215]"),
        ("[intake]\necho_radius_m = -1.0\n", "intake.echo_radius_m must be >= 0"),
        ("[intake]\necho_alt_m = -1.0\n", "intake.echo_alt_m must be >= 0"),
        ("[intake]\necho_speed_mps = -1.0\n", "intake.echo_speed_mps must be >= 0"),
        ("[planning]\nnear_route_m = -5.0\n", "planning.near_route_m must be >= 0"),
        ("[planning]\nseed = -1\n", "planning.seed must be in [0, 4294967296)"),
        ("[loop]\ninitial_latency_s = -0.1\n", "loop.initial_latency_s must be >= 0"),
        ("[loop]\nmax_duration_s = 0.0\n", "loop.max_duration_s must be > 0"),
        # Lists and tables name the element; a bound with both ends names the interval.
        ("[loop]\nwait_options_s = [10.0, -1.0]\n", r"loop.wait_options_s[1] must be > 0"),
        ("[tracking.accel_psd_by_emitter]\n7 = -1.0\n", "tracking.accel_psd_by_emitter.7"),
        ("[planning]\nplan_risk_fraction = 1.5\n", "planning.plan_risk_fraction must be in (0, 1]"),
        ('[mission]\nfinal_action = "crash"\n', "mission.final_action must be one of land"),
        # Cross-field rules, each owned by the dataclass holding the fields.
        ("[intake]\nmin_alt_m = 500.0\nmax_alt_m = 400.0\n", "intake.min_alt_m must be below"),
        ('[intake.adsb_noise]\n"14" = {}\n', None),  # a partial entry: no error
    ],
)
def test_every_key_is_checked_against_its_declaration(tmp_path, text, words):
    if words is None:
        load_config(write(tmp_path, text))
        return
    with pytest.raises(ConfigError, match=re.escape(f"ccrrt.toml: {words}")):
        load_config(write(tmp_path, text))


def test_the_risk_models_alpha_limit_bounds_the_risk_delta():
    # The half-plane model owns its alpha < 0.5; the ellipse allows any Delta in (0, 1).
    assert load_config(None).planning.risk.alpha_limit == 0.5
    cfg = CompanionConfig()
    ellipse = dataclasses.replace(cfg.planning, risk_model="ellipse", risk_delta=0.6)
    validate(dataclasses.replace(cfg, planning=ellipse))
    halfplane = dataclasses.replace(ellipse, risk_model="halfplane")
    with pytest.raises(ConfigError, match="risk_delta must be below 0.5 with the halfplane"):
        validate(dataclasses.replace(cfg, planning=halfplane))


def test_values_set_past_the_loader_are_checked_as_well():
    # The companion's command-line options replace fields and call validate: the same checks,
    # non-finite numbers included; an optional key left unset is not checked.
    cfg = CompanionConfig()
    assert cfg.loop.max_duration_s is None and cfg.planning.work_rate_hz is None
    validate(cfg)
    for section, name, value, words in [
        ("planning", "cruise_speed_mps", math.inf, "planning.cruise_speed_mps must be finite"),
        ("planning", "risk_delta", math.nan, "planning.risk_delta must be finite"),
        ("loop", "max_duration_s", -3.0, "loop.max_duration_s must be > 0"),
    ]:
        bad = dataclasses.replace(getattr(cfg, section), **{name: value})
        with pytest.raises(ConfigError, match=re.escape(f"command line: {words}")):
            validate(dataclasses.replace(cfg, **{section: bad}), "command line")
