"""A real recording replayed by the sim (``sitl_tests.sim.traffic``'s ``replay`` intruder) and
placed on a collision course (``sitl_tests.sim.encounters.recorded``): the reports reach the
companion when the truth is where they say, and the placed aircraft is heard from the start and
at the meeting point at the meeting time."""

import json
from pathlib import Path

import numpy as np
import pytest

from sitl_tests.sim.encounters.pairing import StraightMission
from sitl_tests.sim.encounters.recorded import meeting_row, place_recording
from sitl_tests.sim.recording import load_recording
from sitl_tests.sim.traffic import load_traffic

DATA = Path(__file__).resolve().parent / "data" / "adsb"
GLIDER = DATA / "gliders_alto_adige.json.gz"  # 12 s reports, and gaps of up to 20 min


def _replay(tmp_path: Path, entry: dict):
    path = tmp_path / "traffic.json"
    path.write_text(json.dumps({"times_from": "takeoff", "intruders": [entry]}))
    (intruder,) = load_traffic(path, lla_to_enu=None).intruders
    return intruder


@pytest.mark.parametrize("from_s", [12442.0, 12400.0, 13000.0])
def test_replayed_reports_are_sent_when_the_truth_is_where_they_say(tmp_path, from_s):
    """From a report (12442 s), between two (12400 s: 6 s before one) and in a 19 min gap
    (13000 s: the next report at 13585 s), each report leaves at the time its position is the
    truth's, and the first at ``start_s``, at ``start_enu_m``."""
    entry = {"kind": "replay", "recording": str(GLIDER), "from_s": from_s, "to_s": from_s + 1500,
             "start_enu_m": [100.0, -200.0, 30.0], "start_s": 5.0}  # fmt: skip
    rp = _replay(tmp_path, entry).replay
    assert rp.send_s[0] == pytest.approx(5.0)
    np.testing.assert_allclose(rp.report_pos[0], [100.0, -200.0, 30.0], atol=1e-6)
    truth = np.array([rp.state_at(t)[0] for t in rp.send_s])
    np.testing.assert_allclose(rp.report_pos, truth, atol=1e-6)


@pytest.mark.parametrize("seed", range(8))
def test_a_placed_recording_is_heard_from_the_start_and_meets_the_ownship(tmp_path, seed):
    """The glider placed 300-500 m along the route: its first report within the recording's
    allowed gap (30 s) of take-off, the meeting report sent at the meeting time, at the meeting
    point, where the unequipped ownship is then."""
    rec = load_recording(GLIDER)
    rng = np.random.default_rng([seed, 7])
    mission = StraightMission(alt_m=30.0, north_m=800.0, speed_mps=10.0, climb_s=8.0)
    enc = place_recording(rec, GLIDER, float(rng.uniform(300.0, 500.0)), rng, mission)
    rp = _replay(tmp_path, enc.traffic["intruders"][0]).replay
    assert 0.0 <= rp.send_s[0] <= 30.0
    assert np.max(np.diff(rp.send_s)) <= 30.0
    k = int(np.argmin(np.abs(rp.send_s - enc.meet_s)))
    assert rp.send_s[k] == pytest.approx(enc.meet_s)
    np.testing.assert_allclose(rp.report_pos[k], enc.meet_enu_m, atol=1e-6)
    np.testing.assert_allclose(rp.state_at(enc.meet_s)[0], enc.meet_enu_m, atol=1e-6)
    np.testing.assert_allclose(mission(np.array([enc.meet_s]))[0][:2], enc.meet_enu_m[:2])


def test_no_meeting_row_just_after_a_gap_longer_than_allowed():
    """Around a 19 min gap of the glider's (12442 s to 13585 s): every report picked to meet at
    41 s has reports from 41 s before it on, none more than 30 s apart (the window's start
    too: not the first report after the gap)."""
    rec = load_recording(GLIDER).window(12300.0, 13800.0)
    picks = {meeting_row(rec, 41.0, 60.0, np.random.default_rng(s)) for s in range(200)}
    assert picks - {None}
    for k in picks:
        lo = rec.t_s[k] - 41.0
        inside = rec.t_s[(rec.t_s >= lo) & (rec.t_s <= rec.t_s[k] + 60.0)]
        assert np.max(np.diff([lo, *inside, rec.t_s[k] + 60.0])) <= 30.0, rec.t_s[k]
