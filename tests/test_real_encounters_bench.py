"""bench/real_encounters.py's encounters: a recording meets the ownship at the same place and
time whatever else the run flies (issue 19: flown alone, after another recording and in the
full run, `gliders_alto_adige` at 0.1 Hz was three different encounters, 397, 42 and 22 m)."""

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH))  # the script imports its sibling bench/campaign.py
    try:
        spec = importlib.util.spec_from_file_location(
            "real_encounters", BENCH / "real_encounters.py"
        )
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module


def _placed(bench, names: list[str] | None, name: str, degradation: str) -> dict:
    recs = [bench.load_recording(f) for f in sorted(bench.DATA.glob("*.json.gz"))]
    for seed, rec in bench.selected(recs, names):
        if rec.name == name:
            enc = bench.encounter(rec, bench.DEGRADATIONS[degradation], seed)
            return {"meet_s": enc.meet_s, "meet_enu_m": enc.meet_enu_m, **enc.traffic}
    raise AssertionError(f"{name} not selected")


@pytest.mark.parametrize("degradation", ["0.1 Hz", "dropout 25 s"])
def test_an_encounter_does_not_depend_on_the_other_recordings_flown(bench, degradation):
    full = _placed(bench, None, "gliders_alto_adige", degradation)
    alone = _placed(bench, ["gliders_alto_adige"], "gliders_alto_adige", degradation)
    second = _placed(
        bench, ["gliders_alpi_italiane", "gliders_alto_adige"], "gliders_alto_adige", degradation
    )
    assert alone == full
    assert second == full


def test_an_unknown_recording_name_is_refused(bench):
    recs = [bench.load_recording(f) for f in sorted(bench.DATA.glob("*.json.gz"))[:2]]
    with pytest.raises(ValueError, match="no_such_recording"):
        bench.selected(recs, [recs[0].name, "no_such_recording"])
