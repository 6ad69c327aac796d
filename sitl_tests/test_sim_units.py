"""Unit tests of the sim's pure parts: fault SPEC and channels, PX4 modes, intruder motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_tests.sim.faults import FaultChannel, parse_faults
from sitl_tests.sim.flavors import ARDUPILOT, PX4, px4_custom_mode
from sitl_tests.sim.traffic import Intruder, Turn, heading_cdeg


def test_parse_faults_keys_and_directions():
    f = parse_faults("loss=0.2,dup_out=0.1,reorder_in=0.3,delay_ms=40,outage=10:3,outage=30:2")
    assert (f.inbound.loss, f.outbound.loss) == (0.2, 0.2)
    assert (f.inbound.dup, f.outbound.dup) == (0.0, 0.1)
    assert (f.inbound.reorder, f.outbound.reorder) == (0.3, 0.0)
    assert f.inbound.delay_s == f.outbound.delay_s == pytest.approx(0.04)
    assert f.outages_s == [(10.0, 3.0), (30.0, 2.0)]
    assert f.in_outage(11.0) and not f.in_outage(13.0) and f.in_outage(31.9)
    f = parse_faults("loss_in=0.5,reject_upload=1,stall_upload=1")
    assert (f.inbound.loss, f.outbound.loss, f.reject_upload, f.stall_upload) == (0.5, 0, 1, 1)
    assert not parse_faults("").inbound.active


@pytest.mark.parametrize(
    "spec, named",
    [
        ("lost=0.2", "'lost'"),
        ("loss=2", "'loss'"),
        ("loss=abc", "'loss'"),
        ("outage=5", "'outage'"),
        ("reject_upload=2", "'reject_upload'"),
        ("delay_ms=-1", "'delay_ms'"),
        ("loss", "key=value"),
    ],
)
def test_parse_faults_errors_name_the_key(spec, named):
    with pytest.raises(ValueError, match=named):
        parse_faults(spec)


def _run_channel(seed: int, n: int = 2000, **faults) -> tuple[list, FaultChannel]:
    ch = FaultChannel(parse_faults(",".join(f"{k}={v}" for k, v in faults.items())).inbound,
                      np.random.default_rng(seed))  # fmt: skip
    out = []
    for i in range(n):
        ch.push(i, now_s=i * 0.001)
        out += ch.due(i * 0.001)
    out += ch.due(1e9)
    return out, ch


def test_fault_channel_rates_and_replay():
    out, ch = _run_channel(1, loss=0.2)
    assert len(out) == 2000 - ch.dropped
    assert ch.dropped / 2000 == pytest.approx(0.2, abs=0.03)
    assert _run_channel(1, loss=0.2)[0] == out  # same seed, same faults
    assert _run_channel(2, loss=0.2)[0] != out
    dup, ch = _run_channel(3, dup=0.1)
    assert len(dup) == 2000 + ch.duplicated and ch.duplicated / 2000 == pytest.approx(0.1, abs=0.03)
    reo, ch = _run_channel(4, reorder=0.1)
    assert sorted(reo) == list(range(2000)) and reo != sorted(reo)
    late, _ = _run_channel(5, delay_ms=5)
    assert late == list(range(2000))


def test_px4_custom_mode_encoding():
    # px4_custom_mode.h: uint16 reserved, uint8 main_mode, uint8 sub_mode (little-endian)
    assert px4_custom_mode(4, 4) == 0x04040000  # AUTO.MISSION
    assert px4_custom_mode(3) == 0x00030000  # POSCTL
    assert PX4.mode_from_custom(0x04040000) == "AUTO"
    assert PX4.mode_from_custom(0x03030000) == "POSCTL"  # sub mode ignored outside AUTO
    assert ARDUPILOT.mode_from_custom(6) == "RTL" and ARDUPILOT.mode_from_custom(2) is None
    assert ARDUPILOT.base_mode("AUTO", True) == 0xD9 and ARDUPILOT.base_mode("AUTO", False) == 0x59


def test_intruder_turn_and_heading():
    intr = Intruder(kind="adsb", ident="icao:1", pos=np.zeros(3), vel=np.array([10.0, 0, 0]),
                    turns=[Turn(t_s=0.0, rate_dps=9.0, duration_s=10.0)])  # fmt: skip
    rng = np.random.default_rng(0)
    for k in range(200):
        intr.step(k * 0.05, 0.05, rng)
    # 90 degrees counter-clockwise (left): east becomes north, speed kept
    assert intr.vel[:2] == pytest.approx([0.0, 10.0], abs=1e-6)
    radius = 10.0 / math.radians(9.0)
    assert intr.pos[:2] == pytest.approx([radius, radius], rel=1e-3)
    assert heading_cdeg(np.array([10.0, 0, 0])) == 9000
    assert heading_cdeg(np.array([0.0, -1.0, 0])) == 18000
    assert heading_cdeg(np.array([-1.0, 1.0, 0])) == 31500


def test_intruder_random_acceleration_variance():
    rng = np.random.default_rng(7)
    ends = []
    for _ in range(400):
        intr = Intruder(kind="adsb", ident="icao:1", pos=np.zeros(3), vel=np.zeros(3),
                        accel_psd=0.5)  # fmt: skip
        for k in range(100):
            intr.step(k * 0.05, 0.05, rng)
        ends.append(intr.vel[0])
    # white-noise acceleration: velocity variance grows as accel_psd * t (here 0.5 * 5 s)
    assert np.var(ends) == pytest.approx(2.5, rel=0.2)


def _px4_item(seq: int, command: int, e_m: float = 0.0, n_m: float = 0.0, **kw):
    import pymap3d

    from sitl_tests.sim.mission_items import MissionItem

    home = (-35.363261, 149.165230, 584.0)
    lat, lon, _ = pymap3d.enu2geodetic(e_m, n_m, 0.0, *home)
    p = {"param1": 0.0, "param2": 0.0, "z": 10.0, **kw}
    return MissionItem(seq, 6, command, 0, 1, p["param1"], p["param2"], 0.0, 0.0,
                       round(lat * 1e7), round(lon * 1e7), p["z"])  # fmt: skip


def test_vehicle_do_jump_repeats_then_continues():
    from sitl_tests.sim.vehicle import Vehicle

    items = [
        _px4_item(0, 22),  # takeoff to 10 m here
        _px4_item(1, 16, 0.0, 30.0),
        _px4_item(2, 16, 30.0, 30.0),
        _px4_item(3, 177, param1=1.0, param2=1.0, z=0.0),  # DO_JUMP to 1, once
        _px4_item(4, 16, 30.0, 0.0),
    ]
    v = Vehicle(PX4, (-35.363261, 149.165230, 584.0), lambda: items, gps_fix_s=0.0)
    assert v.arm() == 0 and v.set_mode("AUTO") == 0
    reached = []
    for _ in range(4000):
        v.step(0.05)
        reached += [e[1] for e in v.events if e[0] == "reached"]
        v.events.clear()
        if v.mission_complete:
            break
    assert reached == [0, 1, 2, 1, 2, 4]
    assert v.mission_state() == 5
