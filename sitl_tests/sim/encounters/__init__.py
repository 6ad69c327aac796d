"""Encounters from MIT Lincoln Laboratory's uncorrelated manned-aircraft encounter models.

- ``model.py``: the model files (``models/``, BSD-2, NOTICE there) and their dynamic Bayesian
  network sampler (``load_model``, ``sample_sequence``).
- ``track.py``: a sample flown into a trajectory with the MATLAB's dynamics and limits
  (``fly``, ``sample_intruder``, ``Track``), and the recording the sim's replay intruder plays
  (``recording_doc``, ``write_recording``).
- ``pairing.py``: an intruder placed against the ownship's mission with a stated distribution
  of the closest approach and importance weights (``sample_encounter``, ``PairingSpec``,
  ``StraightMission``, ``Encounter``).
"""

from sitl_tests.sim.encounters.model import MODELS, load_model, parse_model, sample_sequence
from sitl_tests.sim.encounters.pairing import (
    Cpa,
    Encounter,
    PairingSpec,
    PiecewiseUniform,
    StraightMission,
    pair,
    sample_encounter,
)
from sitl_tests.sim.encounters.track import (
    Track,
    fly,
    recording_doc,
    sample_intruder,
    write_recording,
)

__all__ = [
    "MODELS",
    "Cpa",
    "Encounter",
    "PairingSpec",
    "PiecewiseUniform",
    "StraightMission",
    "Track",
    "fly",
    "load_model",
    "pair",
    "parse_model",
    "recording_doc",
    "sample_encounter",
    "sample_intruder",
    "sample_sequence",
    "write_recording",
]
