"""``ccrrt track``: argument errors, and a short run against a scripted autopilot over UDP."""

from __future__ import annotations

import json
import threading

import pytest

from companion.apps.track import main
from tests.test_link import Peer
from tests.traffic_messages import ENCODER, HOME

HOME_ARG = ",".join(map(str, HOME))


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--connect", "udpin:127.0.0.1:0", "--duration", "-1"], "--duration"),
        (["--connect", "udpin:nowhere"], "HOST:PORT"),
        (["--connect", "udpin:127.0.0.1:0", "--reference", "-95,0,0"], "latitude"),
    ],
)
def test_bad_arguments_are_named(argv, words, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv, prog="ccrrt track")
    assert exc.value.code == 2
    assert words in capsys.readouterr().err


def test_unknown_config_key_is_named(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[tracking]\nmax_trakcs = 3\n")
    with pytest.raises(SystemExit):
        main(["--connect", "udpin:127.0.0.1:0", "--config", str(cfg)], prog="ccrrt track")
    assert "tracking.max_trakcs" in capsys.readouterr().err


def test_short_run_writes_the_json_form(tmp_path):
    autopilot = Peer("udpin:127.0.0.1:0", sysid=1)
    out = tmp_path / "tracks.json"
    argv = ["--connect", f"udpout:127.0.0.1:{autopilot.port}", "--duration", "1.5",
            "--json", str(out), "--reference", HOME_ARG, "--quiet"]  # fmt: skip
    result: list[int] = []
    cli = threading.Thread(target=lambda: result.append(main(argv, prog="ccrrt track")))
    cli.start()
    try:
        boot_ms, lat_e7 = 0, int((HOME[0] + 0.01) * 1e7)
        last_lat_e7 = [lat_e7]
        mav = autopilot.conn.mav
        while cli.is_alive():
            autopilot.conn.select(0.05)  # paces the scripted autopilot at ~20 Hz of its time
            autopilot.drain()
            if not autopilot.received:
                continue  # the companion's first heartbeat tells us where it is
            boot_ms += 100
            lat_e7 += 10  # ~1.1 m north per 100 ms: 11 m/s
            autopilot.heartbeat()
            mav.system_time_send(1_700_000_000_000_000 + boot_ms * 1000, boot_ms)
            mav.global_position_int_send(
                boot_ms, int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1e3), 0, 0, 0, 0, 0
            )
            if boot_ms % 500 == 0:
                last_lat_e7[0] = lat_e7
                mav.send(
                    ENCODER.adsb_vehicle_encode(0x4840D6, lat_e7, int(HOME[1] * 1e7), 1, 700000,
                                                 0, 1100, 0, b"UAM123", 14, 1, 0x1FF, 0)
                )  # fmt: skip
    finally:
        cli.join(timeout=10.0)
        autopilot.close()
    assert result == [0]
    snap = json.loads(out.read_text())
    assert set(snap) == {"reference", "time_unix", "counters", "tracks", "tentative"}
    assert snap["reference"] == {"lat": HOME[0], "lon": HOME[1], "alt": HOME[2]}
    assert 1.7e9 < snap["time_unix"] < 1.7e9 + 60  # the vehicle's SYSTEM_TIME clock
    assert snap["counters"]["accepted"] >= 1 and set(snap["counters"]) == {
        "accepted",
        "dropped",
        "tracks",
    }
    # Confirmed after 3 reports (1 s of the scripted clock); on a busy machine the run may end
    # before that, and the aircraft is listed as tentative, with the same fields.
    (track,) = snap["tracks"] + snap["tentative"]
    assert track["id"] == "icao:4840D6"
    assert HOME[0] + 0.01 - 2e-4 < track["lat"] < last_lat_e7[0] * 1e-7 + 2e-4
    assert track["alt_m"] == pytest.approx(700.0, abs=20.0)
    assert len(track["enu_m"]) == 3 and len(track["cov_en_m2"]) == 2
    assert track["last_update_unix"] <= snap["time_unix"]
