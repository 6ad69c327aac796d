"""Cost and quality of the encounter sampler (sitl_tests/sim/encounters).

    python bench/encounter_sampler.py [--encounters 1000] [--models rotorcraft fwse]

Per model, with the default ``PairingSpec`` against the campaign's ``StraightMission``: the
parse time of the model file (cold, once per process), the CPU time of one intruder
(``sample_intruder``, 90 s) and of one encounter (``sample_encounter``, ids 0..N-1), the
proposal draws and model samples an encounter took, the realised closest approach against the
target (the share within 0.2 s and 0.5 m, the largest HMD shortfall), the weights' effective
sample size, and the intruders' mean speed at the CPA weighted and not. CPU times
(``time.process_time``): a busy machine does not inflate them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sitl_tests.sim.encounters.model import (
    FT_M,
    KT_MPS,
    MODELS,
    MODELS_DIR,
    load_model,
    parse_model,
)
from sitl_tests.sim.encounters.pairing import sample_encounter
from sitl_tests.sim.encounters.track import sample_intruder


def bench(name: str, n: int) -> None:
    t0 = time.process_time()
    parse_model(MODELS_DIR / MODELS[name].file)
    parse_s = time.process_time() - t0
    model = load_model(name)
    sample_encounter(0, name)  # the sampling tables, once
    rng = np.random.default_rng(0)
    t0 = time.process_time()
    for _ in range(200):
        sample_intruder(model, rng, 90)
    intruder_ms = (time.process_time() - t0) / 200 * 1e3
    t0 = time.process_time()
    encs = [sample_encounter(i, name) for i in range(n)]
    enc_ms = (time.process_time() - t0) / n * 1e3
    attempts = np.array([e.attempts for e in encs])
    draws = np.array([e.draws for e in encs])
    dt = np.array([abs(e.realised.t_s - e.target.t_s) for e in encs])
    dh = np.array([e.target.hmd_m - e.realised.hmd_m for e in encs])
    w = np.array([e.weight for e in encs])
    speed = np.array([np.hypot(*e.intruder.at(e.target.t_s)[1][:2]) for e in encs]) / KT_MPS
    layer = np.array([e.initial_bins["L"] for e in encs])
    matched = np.mean((dt < 0.2) & (dh < 0.5))
    print(f"{name} ({MODELS[name].file}): parse {parse_s * 1e3:.0f} ms, intruder (90 s) "
          f"{intruder_ms:.2f} ms, encounter {enc_ms:.2f} ms CPU over {n}")  # fmt: skip
    print(f"  per encounter: {attempts.mean():.2f} proposal draws (max {attempts.max()}), "
          f"{draws.mean():.2f} model samples")  # fmt: skip
    print(f"  realised CPA = target (0.2 s, 0.5 m): {100 * matched:.1f} %; HMD shortfall "
          f"> 10 m: {100 * np.mean(dh > 10):.1f} %, largest {dh.max():.0f} m "
          f"({dh.max() / FT_M:.0f} ft)")  # fmt: skip
    print(f"  weights: ESS {w.sum() ** 2 / (w**2).sum() / n:.2f} N; speed at CPA {speed.mean():.0f}"
          f" kt drawn, {np.sum(w * speed) / w.sum():.0f} kt weighted; layer 1 "
          f"{100 * np.mean(layer == 1):.0f} % drawn, "
          f"{100 * np.sum(w * (layer == 1)) / w.sum():.0f} % weighted")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--encounters", type=int, default=1000)
    ap.add_argument("--models", nargs="+", default=sorted(MODELS), choices=sorted(MODELS))
    args = ap.parse_args()
    for name in args.models:
        bench(name, args.encounters)


if __name__ == "__main__":
    main()
