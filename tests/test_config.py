"""Configuration: TOML sections, defaults, and errors that name the bad key."""

from __future__ import annotations

import pytest

from companion.config import CompanionConfig, ConfigError, load_config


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
    cfg = load_config(write(tmp_path, "[tracking.manoeuvre.7]\nsigma_mps = 12.0\n"))
    heli = cfg.tracking.manoeuvre["7"]
    assert (heli.sigma_mps, heli.hover_sigma_mps, heli.full_speed_mps) == (12.0, 4.0, 15.0)
    uav = load_config(write(tmp_path, "[tracking.manoeuvre.14]\ntau_s = 5.0\n"))
    assert uav.tracking.manoeuvre["14"].hover_sigma_mps is None


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.toml"):
        load_config(tmp_path / "nope.toml")
