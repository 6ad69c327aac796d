"""Encounters from MIT Lincoln Laboratory's uncorrelated manned-aircraft encounter models.

- ``model.py``: the model files (``models/``, BSD-2, NOTICE there) and their dynamic Bayesian
  network sampler (``load_model``, ``sample_sequence``).
"""

from sitl_tests.sim.encounters.model import MODELS, load_model, parse_model, sample_sequence

__all__ = ["MODELS", "load_model", "parse_model", "sample_sequence"]
