"""Motion models on real ADS-B: consistency of the tracker's predictions per kind of aircraft,
fitted and held out.

    python bench/adsb_consistency.py [--kind KIND ...] [--white]

Replays tests/data/adsb/ (real recordings from the ``traffic`` package's samples: air-ambulance
helicopters, gliders, calibration and survey flights, a patrol aircraft of unknown kind,
airliners with noisy and spoofed positions) through the intake and tracker
(tests/adsb_replay.py) and prints, per kind (grouped by emitter type) and prediction model, the
share of real reports rejected (used by no track of their address: "rej%") and the share outside
their track's gate ("gate%": rejected, or taken only because the track's own reports explained
them, so the prediction did not hold them), and the NIS of predictions at the next report,
10 s, 15 s and 30 s ahead: its mean (2 when consistent) and the share beyond the chi-square(2)
99 % point (1 % when consistent; the planner's risk domains need the tail). Predictions made
while an aircraft was on the ground (recorded altitude 0: ADS-B surface reports, taxiing) are
left out: the models are for airborne traffic.

Rows per kind:

* "shipped": what ``TrackingConfig()`` ships, scored on every recording of the kind;
* "fitted": the calibration (``best_model``: the prediction model with every tail at most 1 %
  up to the committed horizon and the smallest predicted variance at 10 s and 15 s) fitted on
  every recording of the kind and scored on the same ones (in-sample);
* "held out": leave-one-recording-out: for each recording, the calibration fitted on the kind's
  other recordings and scored on that one, pooled (the figure to expect on aircraft the model
  never saw). A fold whose training recordings admit no model within the grid is reported.

``--white`` adds the white-noise model (q = 0.5 m^2/s^3 in filter and predictions) that the
tracker used before the bounded-growth model.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np
from scipy.stats import norm

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/ is not installed

from companion.config import Manoeuvre, TrackingConfig  # noqa: E402
from planner.obstacles import manoeuvre_variance  # noqa: E402
from tests.adsb_replay import CHI2_2_99, Replay, Samples, recordings, replay, summary  # noqa: E402

HORIZONS = ("next", "10s", "15s", "tc", "30s")
# Up to the committed horizon (planning.committed_horizon_s) after the next report.
CHECKED = ("next", "10s", "15s", "tc")
PRED_Q = (0.0, 0.5, 1.0, 2.0)
SIGMA = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0, 60.0)
TAU = (5.0, 10.0, 15.0, 20.0, 30.0)
# The allowance bounded by kinematics (config.Manoeuvre): REST_SIGMA at rest for every kind (a
# target at rest hovers or is on the ground, whatever its label: extrapolated, no recording
# holds one), rising with the speed bound to sigma at full speed (None: sigma at any speed).
REST_SIGMA = 4.0
FULL_SPEED = (None, 30.0, 60.0, 90.0, 120.0)
STEADY_ACCEL = 0.5  # m/s^2: a track whose velocity changed less over the last 10 s is steady
KIND_NAMES = {7: "rotorcraft", 9: "glider", 1: "light", 3: "airliner", 0: "patrol",
              -1: "any"}  # fmt: skip


def white(q: float) -> TrackingConfig:
    """Constant velocity, white-noise q in filter and predictions, no manoeuvre model."""
    return TrackingConfig(accel_psd_m2ps3=q, predict_accel_psd_m2ps3=q, manoeuvre={},
                          accel_psd_by_emitter={}, predict_accel_psd_by_emitter={})  # fmt: skip


def configured(emitter: int, model: tuple) -> TrackingConfig:
    """The defaults with one kind's prediction model (q, sigma, tau[, hover, full]) replaced."""
    cfg = TrackingConfig()
    key = cfg.kind_of("adsb", emitter)
    q, *manoeuvre = model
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
    return (q, m.sigma_mps, m.tau_s, m.hover_sigma_mps, m.full_speed_mps, m.steady_sigma_mps,
            m.steady_accel_mps2)  # fmt: skip


def as_emitter(group: int) -> int | None:
    """The emitter type the recordings of a group are reported with: their own, or none (0)
    for the pooled "any" group, whose model is the one for an unknown category."""
    return 0 if group < 0 else None


def describe(model: tuple | None) -> str:
    if model is None:
        return "none in the grid"
    q, sigma, tau, *rest = model
    text = f"q {q:g}, OU {sigma:g}/{tau:g}"
    if len(rest) > 2 and rest[2] is not None:
        text += f", steady {rest[2]:g}"
    if rest and rest[0] is not None:
        text += f" ({rest[0]:g} at rest, full at {rest[1]:g})"
    return text


def cells(rep: Replay, model: tuple | None) -> list[str]:
    out = [f"{100 * rep.rejected_fraction:6.2f} {100 * rep.gated_fraction:6.2f}"]
    for h in HORIZONS:
        smp = rep.samples.get(h)
        if smp is None or model is None:
            out.append(f"{'-':>6} {'-':>6}")
            continue
        n, mean, tail = summary(smp.nis(*model))
        out.append(f"{mean:6.2f} {100 * tail:5.1f}%")
    return out


def best_model(samples: dict[str, Samples], classes: bool = True) -> tuple | None:
    """The prediction model (``config.Manoeuvre``'s fields after the white q: q, sigma, tau,
    rest sigma, full speed, steady sigma, steady acceleration) with every tail <= 1 % up to
    the committed horizon and the smallest mean predicted variance at 10 s and 15 s, or None.
    With ``classes`` the tracks that have been flying steadily (``STEADY_ACCEL``) and the
    others each get the smallest sigma that holds their own tails (q, tau, the speed
    dependence shared)."""
    best = None
    for q, tau, full in itertools.product(PRED_Q, TAU, FULL_SPEED):
        rest = None if full is None else REST_SIGMA
        split = {h: samples[h].steady(STEADY_ACCEL) for h in samples} if classes else None
        picked, size = [], 0.0
        for part in (True, False) if classes else (None,):
            sub = {h: s if part is None else s.subset(split[h] == part) for h, s in samples.items()}
            found = _smallest_sigma(sub, q, tau, rest, full or 0.0)
            if found is None:
                break
            picked.append(found)
            for h in ("10s", "15s"):
                smp = sub[h]
                allowance = smp.allowance(found, rest, full or 0.0)
                size += float(np.sum(q * smp.dt**3 / 3 + allowance**2
                                     * manoeuvre_variance(smp.dt, 1.0, tau)))  # fmt: skip
        else:
            sigma = picked[-1]
            steady = picked[0] if classes else None
            model = (q, sigma, tau, rest, full or 0.0, steady, STEADY_ACCEL)
            if best is None or size < best[0]:
                best = (size, model)
    return None if best is None else best[1]


def _smallest_sigma(samples: dict[str, Samples], q: float, tau: float, rest: float | None,
                    full: float) -> float | None:  # fmt: skip
    """The smallest grid sigma whose tails are all <= 1 % (they fall as sigma grows: a
    bisection over the grid), or None."""

    def holds(sigma: float) -> bool:
        model = (q, sigma, tau, rest, full)
        return all(np.mean(samples[h].nis(*model) > CHI2_2_99) <= 0.01 for h in CHECKED
                   if h in samples and len(samples[h].dt))  # fmt: skip

    grid = [s for s in SIGMA if rest is None or s > rest]
    if not grid or not holds(grid[-1]):
        return None
    lo, hi = -1, len(grid) - 1  # grid[hi] holds, grid[lo] does not (or is below the grid)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if holds(grid[mid]) else (mid, hi)
    return grid[hi]


def held_out(recs: list, emitter: int, base: dict[str, Replay]) -> list[tuple]:
    """Leave one recording out: per recording, the model fitted on the others (from their
    replays under the shipped filter, ``base``), and the recording replayed with it: (name,
    model or None, replay) per fold."""
    folds = []
    for rec in recs:
        train = Replay.merge([base[r.name] for r in recs if r is not rec])
        model = best_model(train.samples)
        test = base[rec.name]
        if model is not None:
            test = replay(rec, configured(emitter, model), emitter=as_emitter(emitter)).airborne()
        folds.append((rec.name, model, test))
    return folds


def held_out_cells(folds) -> list[str]:
    reports = max(sum(t.reports for _, _, t in folds), 1)
    gated = sum(t.gated_fraction * t.reports for _, _, t in folds)
    rejected = sum(t.rejected_fraction * t.reports for _, _, t in folds)
    out = [f"{100 * rejected / reports:6.2f} {100 * gated / reports:6.2f}"]
    for h in HORIZONS:
        nis = [t.samples[h].nis(*m) for _, m, t in folds if m is not None and h in t.samples]
        if not nis:
            out.append(f"{'-':>6} {'-':>6}")
            continue
        n, mean, tail = summary(np.concatenate(nis))
        out.append(f"{mean:6.2f} {100 * tail:5.1f}%")
    return out


def widths(cfg: TrackingConfig, horizon_s: float = 15.0, alpha: float = 0.025,
           radius_m: float = 50.0) -> None:  # fmt: skip
    """The shipped models' risk domains at ``horizon_s`` for a slow (5 m/s) and a fast (60 m/s)
    track of each kind, steady and not: the position std the manoeuvre model adds (m) and the
    half-plane domain's width across (2 (Phi^-1(1 - alpha) sigma + r), m: one intruder at the
    planned level Delta / 2, the protected radius r)."""
    z = float(norm.isf(alpha))
    print(f"\n15 s domains (half-plane, alpha {alpha:g}, r {radius_m:g} m): sigma m / width m")
    for key in sorted(cfg.manoeuvre, key=str):
        m = cfg.manoeuvre[key]
        q = cfg.predict_accel_psd_by_emitter.get(key, cfg.predict_accel_psd_m2ps3) or 0.0
        cells = []
        for speed in (5.0, 60.0):
            if m.max_speed_mps is not None and speed > m.max_speed_mps:
                m = cfg.manoeuvre["default"]  # the observed speed wins (Track.effective_manoeuvre)
            for steady in (True, False):
                if not steady and m.steady_sigma_mps is None:
                    continue
                smp = Samples(np.array([horizon_s]), np.zeros((1, 2)), np.zeros((1, 2, 2)),
                              np.zeros((1, 2, 2)), np.array([speed]),
                              np.array([0.0 if steady else np.inf]), np.zeros(1, bool))  # fmt: skip
                a = smp.allowance(m.sigma_mps, m.hover_sigma_mps, m.full_speed_mps,
                                  m.steady_sigma_mps, m.steady_accel_mps2)[0]  # fmt: skip
                qv = q if m.hover_sigma_mps is None else q * min(speed / m.full_speed_mps, 1.0)
                sd = float(np.sqrt(qv * horizon_s**3 / 3
                                   + a**2 * manoeuvre_variance(np.array([horizon_s]), 1.0,
                                                               m.tau_s)[0]))  # fmt: skip
                label = f"{speed:g} m/s" + ("" if m.steady_sigma_mps is None else
                                             (" steady" if steady else " turning"))  # fmt: skip
                cells.append(f"{label}: {sd:.0f} / {2 * (z * sd + radius_m):.0f}")
        print(f"  {key:>8}: " + ", ".join(cells))


def line(kind: str, label: str, cols: list[str]) -> str:
    return "  ".join([f"{kind:<12} {label:<40}", *cols])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kind", nargs="*", choices=sorted(KIND_NAMES.values()), default=None)
    ap.add_argument("--white", action="store_true", help="also score the old white-noise model")
    args = ap.parse_args()
    by_kind: dict[int, list] = {}
    for rec in recordings():
        by_kind.setdefault(rec.emitter_type, []).append(rec)
    # Unknown categories get the model of any aircraft: fitted on every recording.
    by_kind[-1] = [r for recs in by_kind.values() for r in recs]
    defaults = TrackingConfig()
    print(line("kind", "model", [f"{'rej%':>6} {'gate%':>6}"] + [f"{h + ' NIS':>6} {'>99%':>6}"
                                                                 for h in HORIZONS]))  # fmt: skip
    for emitter, recs in sorted(by_kind.items(), key=lambda kv: len(kv[1])):
        kind = KIND_NAMES.get(emitter, f"type {emitter}")
        if args.kind and kind not in args.kind:
            continue
        base = {r.name: replay(r, defaults, emitter=as_emitter(emitter)).airborne() for r in recs}
        every = Replay.merge(list(base.values()))
        if args.white:
            rep = Replay.merge([replay(r, white(0.5), emitter=as_emitter(emitter)).airborne()
                                for r in recs])  # fmt: skip
            print(line(kind, "white q=0.5", cells(rep, (0.5, 0.0, 0.0))))
        shipped = model_of(defaults, emitter)
        print(line(kind, f"shipped: {describe(shipped)}", cells(every, shipped)))
        fitted = best_model(every.samples)
        if fitted is not None:
            refit = Replay.merge([replay(r, configured(emitter, fitted),
                                         emitter=as_emitter(emitter)).airborne()
                                  for r in recs])  # fmt: skip
            print(line(kind, f"fitted: {describe(fitted)}", cells(refit, fitted)))
        else:
            print(line(kind, "fitted: no model in the grid holds 1 %", []))
        if len(recs) > 1:
            folds = held_out(recs, emitter, base)
            print(line(kind, f"held out ({len(folds)} folds)", held_out_cells(folds)))
            for name, model, _ in folds:
                print(f"{'':<12}   without {name}: {describe(model)}")
        n = sum(len(r) for r in recs)
        print(f"{'':<12} ({len(recs)} recordings, {n} reports)")
    widths(defaults)


if __name__ == "__main__":
    main()
