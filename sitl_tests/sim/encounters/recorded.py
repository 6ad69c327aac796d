"""Real recorded aircraft (tests/data/adsb/'s format) placed on a collision course with the
ownship's mission, as the sim's ``replay`` intruder plays them.

``place_recording`` picks one of the recording's reports to meet at (the aircraft moving, the
recording long enough before and after it, no gap over ``max_gap_s``, the window's ends
included), and shifts the recording (not rotated: its own shape and timing) so that at that
report it is where the unequipped ownship (``StraightMission``) is at that time, at the mission's
altitude. The recording's window starts at the ownship's take-off (traffic times "from
take-off"; its first report within ``max_gap_s`` of it): without avoidance every such encounter
is a collision. Degradations (the replay keys of ``sitl_tests.sim.traffic``) go into the entry as
given; ``dropout_before_s`` puts a dropout of that length ending 10 s before the meeting.
Frames: ENU metres from home, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl_tests.sim.encounters.pairing import StraightMission
from sitl_tests.sim.recording import Recording


@dataclass(frozen=True)
class RecordedEncounter:
    """A traffic file with the placed recording, its track id, and when and where it meets the
    ownship (mission s from take-off, ENU m)."""

    traffic: dict
    track_id: str
    meet_s: float
    meet_enu_m: tuple[float, float, float]


def meeting_row(
    rec: Recording, meet_s: float, after_s: float, rng: np.random.Generator,
    max_gap_s: float = 30.0,
) -> int | None:  # fmt: skip
    """A report of ``rec`` to meet at: moving (over 3 m/s), with ``meet_s`` of the recording
    before it and ``after_s`` after, no gap over ``max_gap_s`` in that window (its ends
    included: the aircraft is heard from the window's start on); None if none."""
    t = rec.t_s
    ok = []
    for k in np.flatnonzero(np.nan_to_num(rec.gs_mps) > 3.0):
        lo, hi = t[k] - meet_s, t[k] + after_s
        if lo < t[0] or hi > t[-1]:
            continue
        inside = t[(t >= lo) & (t <= hi)]
        if np.max(np.diff([lo, *inside, hi])) <= max_gap_s:
            ok.append(int(k))
    return int(rng.choice(ok)) if ok else None


def place_recording(
    rec: Recording,
    path: str | Path,
    north_m: float,
    rng: np.random.Generator,
    mission: StraightMission | None = None,
    after_s: float = 60.0,
    dropout_before_s: float | None = None,
    **replay_keys,
) -> RecordedEncounter | None:
    """The recording (file ``path``) placed to meet the ownship ``north_m`` along its mission
    (module docstring); None when the recording has no window to meet at."""
    mission = mission or StraightMission()
    meet_s = mission.climb_s + north_m / mission.speed_mps
    k = meeting_row(rec, meet_s, after_s, rng)
    if k is None:
        return None
    from_s = float(rec.t_s[k] - meet_s)
    win = rec.window(from_s, float(rec.t_s[k]) + after_s)
    at = int(np.argmin(np.abs(win.t_s - meet_s)))
    meet = mission(np.array([meet_s]))[0]
    meet[2] = mission.alt_m
    start = meet - win.enu_m()[at]
    first_s = float(win.t_s[0])  # the window's first report, seconds after from_s
    entry = {
        "kind": "replay",
        "recording": str(path),
        "from_s": from_s,
        "to_s": float(rec.t_s[k]) + after_s,
        "start_enu_m": [float(x) for x in start],
        "start_s": first_s,
        **replay_keys,
    }
    if dropout_before_s is not None:  # in the replay's own seconds: 0 = its first report
        entry["dropouts"] = [[meet_s - 10.0 - dropout_before_s - first_s, dropout_before_s]]
    traffic = {"times_from": "takeoff", "intruders": [entry]}
    icao = int(str(replay_keys["icao"]), 16) if "icao" in replay_keys else rec.icao
    return RecordedEncounter(traffic, f"icao:{icao:06X}", meet_s, tuple(float(x) for x in meet))
