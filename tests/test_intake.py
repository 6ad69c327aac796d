"""Traffic intake: units and flags, noise, ownship and echoes, validation, and bad input."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.config import IntakeConfig, TrackingConfig
from companion.geodesy import EnuFrame
from companion.mavlink.clock import VehicleClock
from companion.traffic.intake import TrafficIntake
from companion.traffic.track_manager import TrackManager
from tests.traffic_messages import HOME, adsb, global_position, heartbeat, utm

OWN = 1


def make_intake(**intake_kw) -> TrafficIntake:
    tracking = intake_kw.pop("tracking", TrackingConfig())
    cfg = IntakeConfig(reference=",".join(map(str, HOME)), **intake_kw)
    intake = TrafficIntake(cfg, TrackManager(tracking), VehicleClock(), ownship_sysid=OWN)
    assert intake.handle(global_position(OWN, 1000), 1.0) == "ownship"
    return intake


def test_adsb_units_flags_and_frame():
    intake = make_intake()
    frame = EnuFrame(*HOME)
    msg = adsb(
        lat_deg=HOME[0] + 0.01,
        lon_deg=HOME[1] + 0.02,
        alt_m=700.0,
        heading_deg=30.0,
        speed_mps=40.0,
        vz_mps=-2.5,
    )
    assert intake.handle(msg, 10.0) == "accepted"
    track = intake.manager.get("icao:4840D6")
    np.testing.assert_allclose(
        track.state[:3], frame.to_enu(HOME[0] + 0.01, HOME[1] + 0.02, 700.0), atol=1e-6
    )
    np.testing.assert_allclose(
        track.state[3:],
        [40 * math.sin(math.radians(30)), 40 * math.cos(math.radians(30)), -2.5],
        atol=1e-9,
    )
    assert track.callsign == "UAM123" and track.source == "adsb"
    # Emitter 14 (UAV) noise: 10 m position, 10 m geometric altitude, 1 m/s velocity.
    np.testing.assert_allclose(np.diag(track.state_cov), [100, 100, 100, 1, 1, 1])


def test_adsb_fields_without_valid_flags_are_not_used():
    intake = make_intake()
    coords_only = 0x01
    assert intake.handle(adsb(icao=0x111111, flags=coords_only, alt_m=9999), 10.0) == "accepted"
    track = intake.manager.get("icao:111111")
    assert not track.has_altitude
    assert track.state_cov[3, 3] == pytest.approx(40.0**2)  # velocity not taken
    no_vz = 0x01 | 0x02 | 0x04 | 0x08
    assert intake.handle(adsb(icao=0x222222, flags=no_vz, vz_mps=30), 10.0) == "accepted"
    t2 = intake.manager.get("icao:222222")
    assert t2.state[5] == 0.0 and t2.state_cov[5, 5] == pytest.approx(25.0)
    assert intake.handle(adsb(icao=0x333333, flags=0x1FE), 10.0) == "no_position"


def test_adsb_noise_grows_with_tslc_and_pressure_altitude():
    intake = make_intake(tslc_growth_mps=5.0, pressure_alt_extra_sigma_m=20.0)
    intake.handle(adsb(icao=0x000001, tslc=5, altitude_type=0, emitter=3), 10.0)
    track = intake.manager.get("icao:000001")
    assert track.t_s == pytest.approx(6.0)  # heard 5 s ago; tslc 1 is fresh: dated 4 s back
    p = track.state_cov
    assert p[0, 0] == pytest.approx(15.0**2 + 20.0**2)  # default emitter noise 15 m, +5 m/s*4 s
    assert p[2, 2] == pytest.approx(15.0**2 + 20.0**2)
    assert intake.handle(adsb(icao=0x000002, tslc=11), 10.0) == "stale"


def test_simulated_flag_honoured_when_configured():
    assert make_intake(accept_simulated=False).handle(adsb(flags=0x1FF), 5.0) == "simulated"
    assert make_intake(accept_simulated=False).handle(adsb(flags=0x1BF), 5.0) == "accepted"


@pytest.mark.parametrize(
    "kwargs, reason",
    [
        ({"lat_deg": 91.0}, "bad_lat_lon"),
        ({"lat_deg": 0.0, "lon_deg": 0.0}, "bad_lat_lon"),
        ({"alt_m": 40000.0}, "bad_altitude"),
        ({"speed_mps": 400.0}, "impossible_speed"),
        ({"vz_mps": 100.0}, "impossible_speed"),
        ({"icao": 0x1000000}, "bad_icao"),
        ({"icao": 0}, "bad_icao"),
    ],
)
def test_invalid_reports_dropped_with_reason(kwargs, reason):
    intake = make_intake()
    assert intake.handle(adsb(**kwargs), 5.0) == reason
    assert intake.counters.dropped[reason] == 1 and len(intake.manager) == 0


def test_bad_heading_is_dropped():
    intake = make_intake()
    msg = adsb()
    msg.heading = 36000
    assert intake.handle(msg, 5.0) == "bad_heading"


def test_duplicates_floods_and_out_of_order():
    intake = make_intake(min_report_interval_s=0.05, duplicate_window_s=2.0)
    assert intake.handle(adsb(), 10.0) == "accepted"
    assert intake.handle(adsb(), 10.5) == "duplicate"  # same content, same tslc, within window
    assert intake.handle(adsb(tslc=1), 12.5) == "duplicate"  # resent stale copy: tslc grew
    assert intake.handle(adsb(lat_deg=HOME[0] + 0.0101), 10.03) == "rate_limited"
    assert intake.handle(adsb(lat_deg=HOME[0] + 0.0101), 9.0) == "out_of_order"
    assert intake.handle(adsb(), 12.5) == "accepted"  # a repeat after the window updates


def test_a_jump_is_gated_and_counted_and_never_moves_the_track():
    intake = make_intake()
    deg_per_m = 1.0 / (111_320 * math.cos(math.radians(HOME[0])))
    for k in range(3):  # a real aircraft flying east at 20 m/s: confirmed
        assert intake.handle(adsb(lon_deg=HOME[1] + 20 * k * deg_per_m), 10.0 + k) == "accepted"
    far = HOME[0] + 0.5  # ~55 km away, the next seconds
    for k, lat in enumerate((far, far + 0.0001, far + 0.0002)):
        assert intake.handle(adsb(lat_deg=lat), 12.5 + k) == "gate"
    assert intake.counters.dropped["gate"] == 3 and intake.manager.counters.gated == 3
    track = intake.manager.get("icao:4840D6")
    assert track.n_updates == 3 and track.confirmed and track.state[1] < 2000.0
    assert intake.manager.get("icao:4840D6#2").n_updates == 3  # the competing hypothesis


def test_ownship_messages_and_echoes_are_never_traffic():
    intake = make_intake(ownship_icao=0xABCDEF)
    assert intake.handle(global_position(OWN, 2000, alt_m=700.0), 2.0) == "ownship"
    assert intake.handle(adsb(icao=0xABCDEF), 2.1) == "ownship_echo"
    # Another address right on the ownship, same altitude and velocity: its own echo.
    echo = adsb(icao=0x000777, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=705.0, speed_mps=0.5)
    assert intake.handle(echo, 2.2) == "ownship_echo"
    # Same place but 20 m/s: a real intruder.
    close = adsb(icao=0x000778, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=705.0, speed_mps=20.0)
    assert intake.handle(close, 2.3) == "accepted"
    assert intake.handle(utm(OWN), 2.4) == "ownship"
    assert len(intake.manager) == 1
    c = intake.counters
    assert c.accepted + sum(c.dropped.values()) == c.received == 4


def test_an_aircraft_heard_away_is_never_its_echo_when_it_meets_the_ownship():
    """A position-only aircraft (a network feed's glider: no velocity to tell it from the
    ownship) heard 1.1 km away, then reported right on the ownship: traffic, and its track goes
    on. The real flight this comes from (bench/real_encounters.py, alpi position only) dropped
    the report at the meeting as an echo, and the aircraft was never confirmed. An address
    first heard on the ownship, or within twice the echo bounds of it, is still its echo."""
    intake = make_intake()
    assert intake.handle(global_position(OWN, 2000, alt_m=700.0), 2.0) == "ownship"
    no_vel = {"flags": 0x1FF & ~(0x04 | 0x08 | 0x80), "speed_mps": 0.0, "heading_deg": 0.0}
    assert intake.handle(adsb(**no_vel), 2.0) == "accepted"  # HOME + 0.01 deg lat: 1.1 km N
    assert intake.handle(adsb(lat_deg=HOME[0], lon_deg=HOME[1], alt_m=705.0, **no_vel),
                         30.0) == "accepted"  # fmt: skip
    assert intake.manager.get("icao:4840D6").n_updates == 2
    # Heard 45 m off the ownship first (inside twice the 30 m echo radius): its echo after.
    deg_per_m = 1.0 / 111_320
    near = adsb(icao=0x000779, lat_deg=HOME[0] + 45 * deg_per_m, lon_deg=HOME[1], alt_m=705.0,
                **no_vel)  # fmt: skip
    assert intake.handle(near, 31.0) == "accepted"
    echo = adsb(icao=0x000779, lat_deg=HOME[0], lon_deg=HOME[1], alt_m=705.0, **no_vel)
    assert intake.handle(echo, 32.0) == "ownship_echo"


def test_mavlink_vehicles_need_a_heartbeat_and_use_their_own_clock():
    intake = make_intake()
    assert intake.handle(global_position(7, 5000, alt_m=650.0), 5.0) == "no_heartbeat"
    assert intake.handle(heartbeat(6, mav_type=6, autopilot=8), 5.0) == "ignored"  # a GCS
    assert intake.handle(global_position(6, 5000), 5.0) == "no_heartbeat"
    assert intake.handle(heartbeat(7), 5.0) == "ignored"
    # Sent at its 5.00, 5.25, 6.00 s; received 0.05, 0.35, 0.10 s later: the least delay
    # (0.05 s) maps its clock, so a late delivery is stamped when it was sent, not received.
    assert intake.handle(global_position(7, 5000, vel_ned_mps=(0, 10, 0)), 105.05) == "accepted"
    assert intake.handle(global_position(7, 5250, lat_deg=HOME[0] + 1e-6), 105.60) == "accepted"
    assert intake.manager.get("sysid:7").t_s == pytest.approx(105.30)
    assert intake.handle(global_position(7, 6000, lat_deg=HOME[0] + 2e-6), 106.10) == "accepted"
    assert intake.manager.get("sysid:7").t_s == pytest.approx(106.05)
    assert intake.handle(global_position(7, 6000), 106.2) == "duplicate"
    assert intake.handle(global_position(7, 5900), 106.2) == "time_backwards"
    assert intake.manager.get("icao:000007") is None  # sysid and ICAO ids never mix


def test_a_generic_multirotor_is_tracked_and_an_odid_transmitter_is_not():
    """MAV_TYPE 43 (generic multirotor) is a vehicle; 34 (Open Drone ID) is a peripheral."""
    intake = make_intake()
    assert intake.handle(heartbeat(8, mav_type=43), 5.0) == "ignored"
    assert intake.handle(global_position(8, 5000), 5.1) == "accepted"
    assert intake.manager.get("sysid:8") is not None
    assert intake.handle(heartbeat(9, mav_type=34), 5.0) == "ignored"
    assert intake.handle(global_position(9, 5000), 5.1) == "no_heartbeat"


def test_utm_uses_its_accuracy_fields():
    intake = make_intake()
    assert intake.handle(utm(9, h_acc_m=2.0, v_acc_m=3.0, vel_acc_mps=0.3), 5.0) == "accepted"
    track = intake.manager.get("uas:010203")
    np.testing.assert_allclose(np.diag(track.state_cov), [4, 4, 9, 0.09, 0.09, 0.09])
    np.testing.assert_allclose(track.state[3:5], [0.0, 5.0], atol=1e-9)  # 5 m/s north
    no_id = utm(9, flags=0x7F & ~0x02)
    assert intake.handle(no_id, 5.0) == "accepted" and intake.manager.get("sysid:9") is not None


def test_reference_needed_before_traffic():
    cfg = IntakeConfig(reference="home")
    intake = TrafficIntake(cfg, TrackManager(), VehicleClock(), ownship_sysid=OWN)
    assert intake.handle(global_position(OWN, 1000), 1.0) == "ownship"
    assert intake.handle(adsb(), 2.0) == "no_reference"
    first_fix = TrafficIntake(IntakeConfig(), TrackManager(), VehicleClock(), ownship_sysid=OWN)
    assert first_fix.handle(adsb(), 1.0) == "no_reference"
    first_fix.handle(global_position(OWN, 1000), 1.0)
    assert first_fix.frame == EnuFrame(*HOME)
    assert first_fix.handle(adsb(), 2.0) == "accepted"


# ---------------------------------------------------------------- bad input, property-based

FIELDS = {
    "ADSB_VEHICLE": [
        "ICAO_address",
        "lat",
        "lon",
        "altitude_type",
        "altitude",
        "heading",
        "hor_velocity",
        "ver_velocity",
        "callsign",
        "emitter_type",
        "tslc",
        "flags",
    ],
    "UTM_GLOBAL_POSITION": [
        "time",
        "uas_id",
        "lat",
        "lon",
        "alt",
        "vx",
        "vy",
        "vz",
        "h_acc",
        "v_acc",
        "vel_acc",
        "flags",
    ],
    "GLOBAL_POSITION_INT": ["time_boot_ms", "lat", "lon", "alt", "vx", "vy", "vz"],
    "HEARTBEAT": ["type", "autopilot"],
    "HOME_POSITION": ["latitude", "longitude", "altitude"],
}

any_value = st.one_of(
    st.integers(min_value=-(2**64), max_value=2**64),
    st.sampled_from([0, 1, 0x1FF, 0xFFFF, 0x7F, 2**31 - 1, -(2**31), 36000, 0xFFFFFF]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.none(),
    st.text(max_size=5),
    st.binary(max_size=20),
    st.lists(st.integers(-300, 300), max_size=20),
)


@st.composite
def fake_message(draw):
    mtype = draw(st.sampled_from(sorted(FIELDS) + ["STATUSTEXT"]))
    src = draw(st.one_of(st.integers(0, 255), st.none(), st.text(max_size=2)))
    fields = {name: draw(any_value) for name in FIELDS.get(mtype, [])}
    missing = draw(st.lists(st.sampled_from(FIELDS.get(mtype, ["x"])), max_size=2))
    for name in missing:
        fields.pop(name, None)
    msg = SimpleNamespace(**fields)
    msg.get_type = lambda: mtype
    msg.get_srcSystem = lambda: src
    return msg


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    messages=st.lists(
        st.one_of(
            fake_message(),
            st.builds(
                adsb,
                icao=st.integers(1, 50),
                tslc=st.integers(0, 255),
                flags=st.integers(0, 0xFFFF),
                heading_deg=st.floats(0, 359.9),
                speed_mps=st.floats(0, 600),
                vz_mps=st.floats(-300, 300),
                alt_m=st.floats(-2000, 50000),
                lat_deg=st.floats(-90, 90),
                lon_deg=st.floats(-180, 180),
                altitude_type=st.integers(0, 1),
                emitter=st.integers(0, 255),
            ),
            st.builds(
                global_position,
                sysid=st.integers(1, 9),
                time_boot_ms=st.integers(0, 2**32 - 1),
                lat_deg=st.floats(-90, 90),
                lon_deg=st.floats(-180, 180),
                alt_m=st.floats(-1000, 30000),
            ),
            st.builds(heartbeat, sysid=st.integers(1, 9), mav_type=st.integers(0, 50)),
        ),
        max_size=40,
    ),
    times=st.lists(st.floats(-1e6, 1e6), min_size=40, max_size=40),
)
def test_arbitrary_messages_never_crash_and_counters_add_up(messages, times):
    intake = make_intake(tracking=TrackingConfig(max_tracks=8))
    for msg, t in zip(messages, times, strict=False):
        result = intake.handle(msg, t)
        assert isinstance(result, str)
    c = intake.counters
    assert c.accepted + sum(c.dropped.values()) == c.received
    assert "internal_error" not in c.dropped
    assert len(intake.manager) <= 8
    for track in intake.manager.tracks():
        assert np.all(np.isfinite(track.state)) and np.all(np.isfinite(track.state_cov))


def test_random_bytes_through_the_parser_never_reach_intake_as_traffic():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    rng = np.random.default_rng(1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    intake = make_intake()
    blob = rng.integers(0, 256, 20000, dtype=np.uint8).tobytes()
    for msg in parser.parse_buffer(blob) or []:
        intake.handle(msg, 3.0)
    c = intake.counters
    assert c.accepted + sum(c.dropped.values()) == c.received


def test_flood_of_invented_addresses_stays_bounded_in_tracks_memory_and_time():
    """100 000 ADS-B reports, each from a new random ICAO address at a random place within
    20 km: no address is reported twice, so none is confirmed (no phantom obstacle); the
    tentative pool never exceeds max_tentative, and intake's per-address memory stays within
    4 x max_tracks. (Its speed is bench/track_bench.py's to measure.)"""
    limit = TrackingConfig().max_tentative
    intake = make_intake(min_report_interval_s=0.0)
    frame = EnuFrame(*HOME)
    rng = np.random.default_rng(7)
    n = 100_000
    icaos = rng.choice(np.arange(1, 0xFFFFFF), size=n, replace=False)
    east, north = rng.uniform(-20000, 20000, (2, n))
    lla = frame.to_lla(np.stack([east, north, np.full(n, 100.0)], axis=1))
    msgs = []
    for i in range(n):
        msg = SimpleNamespace(
            ICAO_address=int(icaos[i]),
            lat=int(lla[i, 0] * 1e7),
            lon=int(lla[i, 1] * 1e7),
            altitude_type=1,
            altitude=int(lla[i, 2] * 1e3),
            heading=9000,
            hor_velocity=2000,
            ver_velocity=0,
            callsign=b"FAKE",
            emitter_type=14,
            tslc=0,
            flags=0x1FF,
        )
        msg.get_type = lambda: "ADSB_VEHICLE"
        msg.get_srcSystem = lambda: OWN
        msgs.append(msg)
    start = time.perf_counter()
    for i, msg in enumerate(msgs):
        intake.handle(msg, 10.0 + i * 1e-4)
        if i % 997 == 0:
            assert len(intake.manager) <= limit
    elapsed = time.perf_counter() - start
    print(f"flood: {n} invented addresses in {elapsed:.2f} s ({n / elapsed:.0f} msg/s)")
    assert len(intake.manager) == limit and intake.manager.n_confirmed == 0
    assert intake.manager.obstacles(20.0, 60.0)[0] == []
    assert len(intake._last_adsb) <= 4 * 256 and len(intake._source_clocks) == 0
    c = intake.counters
    assert c.received == n and c.accepted + sum(c.dropped.values()) == n
