"""Motion models on real ADS-B: consistency of the tracker's predictions per kind of aircraft.

    python bench/adsb_consistency.py [--calibrate]

Replays tests/data/adsb/ (real recordings from the ``traffic`` package's samples: air-ambulance
helicopters, gliders that circle, calibration flights that turn, airliners with noisy and
spoofed positions) through the intake and tracker (tests/adsb_replay.py) and prints, per kind
and prediction model, the share of real reports the gate rejects and the NIS of predictions at
the next report, 10 s and 30 s ahead: its mean (2 when consistent) and the share beyond the
chi-square(2) 99 % point (1 % when consistent; the planner's risk ellipses need the tail).

Models: "white q=0.5" is constant velocity with white-noise acceleration q = 0.5 m^2/s^3 in the
filter and the predictions (the model before the bounded-growth one); "defaults" is what
``TrackingConfig()`` ships (filter q and prediction model per emitter type).

``--calibrate`` searches, per kind, the filter q (gate rejections of real reports at most
0.3 %) and then the prediction model (white q, manoeuvre sigma and tau) with the smallest
predicted variance at 10 s and 30 s whose tail is at most 1 % at every horizon.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/ is not installed

from companion.config import Manoeuvre, TrackingConfig  # noqa: E402
from planner.obstacles import manoeuvre_variance  # noqa: E402
from tests.adsb_replay import CHI2_2_99, Replay, recordings, replay, summary  # noqa: E402

HORIZONS = ("next", "10s", "15s", "30s")
CHECKED = ("next", "10s", "15s")  # up to the committed horizon (planning.committed_horizon_s)
FILTER_Q = (0.5, 2.0, 10.0, 50.0)
CALIBRATION_ROUNDS = 3
PRED_Q = (0.0, 0.05, 0.2, 0.5, 1.0, 2.0)
SIGMA = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
TAU = (5.0, 10.0, 15.0, 20.0, 30.0, 60.0)


def white(q: float) -> TrackingConfig:
    """Constant velocity, white-noise q in filter and predictions, no manoeuvre model."""
    return TrackingConfig(accel_psd_m2ps3=q, predict_accel_psd_m2ps3=q, manoeuvre={},
                          accel_psd_by_emitter={}, predict_accel_psd_by_emitter={})  # fmt: skip


def configured(
    emitter: int, filter_q: float, model: tuple[float, float, float] | None = None
) -> TrackingConfig:
    """The defaults with one emitter type's filter q (and prediction model) replaced."""
    cfg = TrackingConfig()
    key = str(emitter)
    q, *manoeuvre = model_of(cfg, emitter) if model is None else model
    cfg.accel_psd_by_emitter = {**cfg.accel_psd_by_emitter, key: filter_q}
    cfg.predict_accel_psd_by_emitter = {**cfg.predict_accel_psd_by_emitter, key: q}
    cfg.manoeuvre = {**cfg.manoeuvre, key: Manoeuvre(*manoeuvre)}
    return cfg


def model_of(cfg: TrackingConfig, emitter: int) -> tuple:
    """(prediction q, manoeuvre sigma, tau, hover sigma, full speed) the tracker uses for an
    emitter type (``Samples.nis``'s arguments)."""
    key = cfg.kind_of("adsb", emitter)
    q = cfg.predict_accel_psd_by_emitter.get(key, cfg.predict_accel_psd_m2ps3)
    if q is None:
        q = cfg.accel_psd_by_emitter.get(key, cfg.accel_psd_m2ps3)
    m = cfg.manoeuvre.get(key, Manoeuvre(0.0, 0.0))
    return q, m.sigma_mps, m.tau_s, m.hover_sigma_mps, m.full_speed_mps


def row(kind: str, label: str, rep: Replay, model: tuple[float, float, float]) -> str:
    cells = [f"{kind:<12} {label:<34} {100 * rep.gated_fraction:6.2f}"]
    for h in HORIZONS:
        smp = rep.samples.get(h)
        n, mean, tail = summary(smp.nis(*model)) if smp else (0, float("nan"), float("nan"))
        cells.append(f"{mean:6.2f} {100 * tail:5.1f}%")
    return "  ".join(cells)


def slow_rows(kind: str, rep: Replay, model: tuple) -> None:
    """The predictions made below the model's full speed (speed bound, m/s): their share
    beyond the 99 % point per horizon with the speed-dependent allowance and with the
    full one at every speed, and the smallest constant sigma that holds them all."""
    q, sigma, tau, hover, full = model
    for label, args in ((f"slow, {hover:g} at rest", model), (f"slow, {sigma:g} always",
                                                            (q, sigma, tau))):  # fmt: skip
        cells = [f"{kind:<12} {label:<34} {'':>6}"]
        for h in HORIZONS:
            smp = rep.samples.get(h)
            if smp is None:
                continue
            slow = smp.speed < full
            nis = smp.nis(*args)[slow]
            tail = 100 * np.mean(nis > CHI2_2_99) if nis.size else 0.0
            cells.append(f"n {slow.sum():3d} {tail:5.1f}%")
        print("  ".join(cells))
    need = [
        s for s in SIGMA
        if all(not np.any(rep.samples[h].nis(q, s, tau)[rep.samples[h].speed < full] > CHI2_2_99)
               for h in CHECKED)
    ]  # fmt: skip
    held = f"{min(need):g}" if need else f"none up to {max(SIGMA):g}"
    print(f"{'':<12} the smallest constant sigma with no slow prediction beyond: {held}")


def best_model(rep: Replay) -> tuple[float, float, float] | None:
    """The prediction model with every tail <= 1 % up to the committed horizon and the
    smallest mean predicted variance at 10 s and 15 s, or None."""
    best = None
    for q, sigma, tau in itertools.product(PRED_Q, SIGMA, TAU):
        if any(np.mean(rep.samples[h].nis(q, sigma, tau) > CHI2_2_99) > 0.01 for h in CHECKED):
            continue
        size = sum(float(np.mean(q * rep.samples[h].dt**3 / 3
                                 + manoeuvre_variance(rep.samples[h].dt, sigma, tau)))
                   for h in ("10s", "15s"))  # fmt: skip
        if best is None or size < best[0]:
            best = (size, (q, sigma, tau))
    return None if best is None else best[1]


def calibrate(kind: str, recs, emitter: int) -> None:
    """Per filter q: the best model, then again on the tracks that model gates (the gate uses
    the prediction model, so the samples depend on it), and the result replayed once more."""
    print(f"\ncalibrating {kind} (emitter type {emitter}): per filter q, the smallest model")
    for fq in FILTER_Q:
        model = None
        for _ in range(CALIBRATION_ROUNDS):
            rep = Replay.merge([replay(r, configured(emitter, fq, model)) for r in recs])
            found = best_model(rep)
            if found is None or found == model:
                break
            model = found
        if model is None:
            print(f"  filter q {fq:5g}: no model with every tail <= 1 %")
            continue
        final = Replay.merge([replay(r, configured(emitter, fq, model)) for r in recs])
        print(row(kind, f"q_f {fq:g}, q {model[0]:g}, OU {model[1]:g}/{model[2]:g}", final,
                  model))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--calibrate", action="store_true")
    args = ap.parse_args()
    by_kind: dict[str, list] = {}
    for rec in recordings():
        by_kind.setdefault(rec.kind, []).append(rec)
    defaults = TrackingConfig()
    print(f"{'kind':<12} {'model':<34} {'gated%':>6}  " + "  ".join(
        f"{h + ' NIS':>6} {'>99%':>6}" for h in HORIZONS))  # fmt: skip
    for kind, recs in by_kind.items():
        emitter = recs[0].emitter_type
        n = sum(len(r) for r in recs)
        for label, cfg in (("white q=0.5", white(0.5)), ("defaults", defaults)):
            rep = Replay.merge([replay(r, cfg) for r in recs])
            model = model_of(cfg, emitter)
            filt = cfg.accel_psd_by_emitter.get(cfg.kind_of("adsb", emitter), cfg.accel_psd_m2ps3)
            desc = f"{label}: q_f {filt:g}, q {model[0]:g}, OU {model[1]:g}/{model[2]:g}"
            if model[3] is not None:
                desc += f" ({model[3]:g} at rest)"
            print(row(kind, desc, rep, model))
            if label == "defaults" and model[3] is not None:
                slow_rows(kind, rep, model)
        print(f"{'':<12} ({len(recs)} recordings, {n} reports)")
    if args.calibrate:
        for kind, recs in by_kind.items():
            calibrate(kind, recs, recs[0].emitter_type)


if __name__ == "__main__":
    main()
