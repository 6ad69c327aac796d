"""Mixture predictions on real ADS-B: the straight-and-turning mixture (``tracking.mixture``,
companion/traffic/turns.py) beside the single Gaussian the companion uses by default.

    python bench/adsb_mixture.py [--window S]

Replays tests/data/adsb/ through the intake and tracker (tests/adsb_replay.py's intake and
reports, the shipped filter; the mixture changes predictions only, never the filter or the
gate) and scores every airborne prediction against the later report, at the next report, 10 s
and 15 s ahead (up to the committed horizon). Per prediction the tracker's straight obstacle
(the single Gaussian) and its turn-rate estimate are kept; each model is then scored offline:

* "outside": the share of later reports outside the prediction's 99 % domain, with the
  report's noise added to each covariance (the NIS test of bench/adsb_consistency.py): for the
  single Gaussian NIS beyond the chi-square(2) 99 % point; for the mixture, outside the union
  of its components' ellipses at the levels ``planner.chance.mixture_levels`` gives them for a
  total of 1 % (the ellipse model), which is the mixture's "beyond the 99 % point";
* "radius": the domains' size at 10 s and 15 s, sqrt(sum_k k_k sqrt(det Sigma_k)) (m): the
  radius of a disc of the domains' total area (for one Gaussian sqrt(k) times its geometric
  mean std), from the prediction covariances alone.

The mixture's settings (turn weight, the turning component's allowance as a fraction of the
kind's, the straight one's as a fraction, the least turn rate) are fitted on a grid: the
smallest mean radius at 10 s and 15 s with, for every kind and horizon, the share outside at
most max(1 %, the single Gaussian's). "fitted": on every recording, scored on the same;
"held out": leave one recording out (fitted on the others, scored on it), pooled per kind.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/ is not installed

from companion.config import Manoeuvre, TrackingConfig  # noqa: E402
from companion.traffic.tracking import speed_bound_mps  # noqa: E402
from planner.chance import RISK_MODELS, mixture_levels  # noqa: E402
from planner.obstacles import MixtureObstacle, manoeuvre_variance  # noqa: E402
from tests.adsb_replay import CHI2_2_99, intake_for, recordings, report  # noqa: E402

HORIZONS = ("next", "10s", "15s")
SIZED = ("10s", "15s")
KIND_NAMES = {7: "rotorcraft", 9: "glider", 1: "light", 3: "airliner", 0: "patrol"}
WEIGHTS = (0.5, 0.7, 0.8, 0.9, 0.95)
TURN_FRACTIONS = (0.2, 0.3, 0.4, 0.5, 0.7, 1.0)
STRAIGHT_FRACTIONS = (0.6, 0.8, 1.0)
MIN_RATES = (0.02, 0.05, 0.1)
ALPHA = 0.01
ELLIPSE = RISK_MODELS["ellipse"]


@dataclass
class Cases:
    """Predictions scored at one horizon: ``dt`` (n,) s, ``err`` (n, 2) report minus the
    straight mean (ENU m), ``base`` (n, 2, 2) the propagated estimate covariance, ``r`` the
    report's, ``sigma`` (n,) the kind's manoeuvre std for the prediction (m/s), ``tau`` and
    ``q`` (n,) the kind's time constant and white q, ``rate`` (n,) the turn-rate estimate
    (rad/s, NaN: none), ``vel`` (n, 2) the estimated velocity, ``kind`` (n,) emitter type."""

    dt: np.ndarray
    err: np.ndarray
    base: np.ndarray
    r: np.ndarray
    sigma: np.ndarray
    tau: np.ndarray
    q: np.ndarray
    rate: np.ndarray
    vel: np.ndarray
    kind: np.ndarray

    def subset(self, mask: np.ndarray) -> Cases:
        return Cases(*(getattr(self, f.name)[mask] for f in dataclasses.fields(self)))

    @staticmethod
    def merge(parts: list[Cases]) -> Cases:
        return Cases(*(np.concatenate([getattr(p, f.name) for p in parts])
                       for f in dataclasses.fields(Cases)))  # fmt: skip


def _sigma(m: Manoeuvre, speed: float, accel: float) -> float:
    """The manoeuvre std a track uses (``Track.manoeuvre_sigma``) at its speed bound and recent
    acceleration."""
    sigma = m.sigma_mps
    if m.steady_sigma_mps is not None and accel <= m.steady_accel_mps2:
        sigma = m.steady_sigma_mps
    if m.hover_sigma_mps is None:
        return sigma
    return m.hover_sigma_mps + (sigma - m.hover_sigma_mps) * min(speed / m.full_speed_mps, 1.0)


def replay_cases(rec, cfg: TrackingConfig) -> dict[str, Cases]:
    """One recording's airborne predictions per horizon (module docstring)."""
    cfg = dataclasses.replace(cfg, set_aside_prob=0.0, mixture=True, mixture_min_turn_rate_rps=0.0)
    kind = cfg.kind_of("adsb", rec.emitter_type)
    man = cfg.manoeuvre.get(kind, Manoeuvre(0.0, 0.0))
    q = cfg.predict_accel_psd_by_emitter.get(kind, cfg.predict_accel_psd_m2ps3)
    rows: dict[str, list] = defaultdict(list)
    for seg in rec.segments(cfg.delete_after_s):
        if len(seg) < 4:
            continue
        intake = intake_for(seg, cfg)
        manager = intake.manager
        track_id = f"icao:{seg.icao:06X}"
        pos = seg.enu_m()
        r = intake.config.noise_for_emitter(seg.emitter_type).pos_sigma_m ** 2 * np.eye(2)
        t = seg.t_s + 1.0
        made = {}
        for k in range(len(seg)):
            intake.handle(report(seg, k), float(t[k]))
            for obs in manager.obstacles(float(t[k]), 0.0, n_times=1)[0]:
                if obs.name == track_id:
                    made[k] = obs
        tol = max(0.6, 0.5 * float(np.median(np.diff(seg.t_s))))
        keys = np.array(sorted(made))
        for j, obs in made.items():
            if seg.alt_m[j] <= 0.0:
                continue  # on the ground: the models are for airborne traffic
            mixed = isinstance(obs, MixtureObstacle)
            straight = obs.components[0] if mixed else obs
            rate = obs.components[1].turn_rate_rps if mixed else np.nan
            back = keys[(t[keys] <= t[j] - 5.0) & (t[keys] >= t[j] - 20.0)]
            accel = np.inf
            if back.size:
                i = int(back[np.argmin(np.abs(t[back] - (t[j] - 10.0)))])
                prev = made[i].components[0] if isinstance(made[i], MixtureObstacle) else made[i]
                accel = float(np.hypot(*(straight.state[2:] - prev.state[2:]))) / (t[j] - t[i])
            speed = speed_bound_mps(straight.state[2:], straight.state_cov[2:, 2:])
            sigma = _sigma(man, speed, accel)
            bare = dataclasses.replace(straight, accel_psd=0.0, manoeuvre_sigma_mps=0.0)
            targets = [("next", j + 1)] if j + 1 < len(seg) else []
            for h in (10.0, 15.0):
                k = int(np.argmin(np.abs(t - (t[j] + h))))
                if k > j and abs(t[k] - t[j] - h) <= tol:
                    targets.append((f"{h:g}s", k))
            for label, k in targets:
                mean, cov = bare.predict(np.array([t[k] - t[j]]))
                case = (t[k] - t[j], pos[k, :2] - mean[0], cov[0], r, sigma, man.tau_s, q,
                        rate, straight.state[2:], rec.emitter_type)  # fmt: skip
                rows[label].append(case)
    return {
        label: Cases(*(np.array([x[i] for x in got]) for i in range(10)))
        for label, got in rows.items()
    }


def _arc_offset(vel: np.ndarray, rate: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The turning mean's offset from the straight one after d s (n, 2)."""
    w = np.where(np.abs(rate) > 1e-9, rate, 1e-9)
    a, b = np.sin(w * d) / w - d, (1.0 - np.cos(w * d)) / w
    return np.column_stack([a * vel[:, 0] - b * vel[:, 1], b * vel[:, 0] + a * vel[:, 1]])


def _covs(c: Cases, fraction: float) -> np.ndarray:
    """Prediction covariances (n, 2, 2) with ``fraction`` of the kind's allowance."""
    # manoeuvre_variance takes one tau: each case's, through dt / tau (unit sigma and tau).
    extra = c.q * c.dt**3 / 3.0 + (fraction * c.sigma) ** 2 * c.tau**2 * manoeuvre_variance(
        c.dt / c.tau, 1.0, 1.0
    )
    return c.base + extra[:, None, None] * np.eye(2)


def _nis(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])


def _spread(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.linalg.det(cov))


def score(c: Cases, model: tuple | None) -> tuple[np.ndarray, np.ndarray]:
    """(outside (n,) bool, radius (n,) m) of each case under the single Gaussian (``model``
    None) or the mixture (weight, turn fraction, straight fraction, least rate)."""
    single = _covs(c, 1.0)
    out = _nis(c.err, single + c.r) > CHI2_2_99
    radius = np.sqrt(CHI2_2_99 * _spread(single))
    if model is None:
        return out, radius
    weight, turn, straight, min_rate = model
    mixed = np.nan_to_num(np.abs(c.rate), nan=0.0) >= max(min_rate, 1e-12)
    if not mixed.any():
        return out, radius
    m = c.subset(mixed)
    s_cov, t_cov = _covs(m, straight), _covs(m, turn)
    spreads = np.array([_spread(s_cov + m.r), _spread(t_cov + m.r)])
    _, ks = mixture_levels(ALPHA, np.array([1.0 - weight, weight]), spreads, ELLIPSE)
    t_err = m.err - _arc_offset(m.vel, m.rate, m.dt)
    out = out.copy()
    radius = radius.copy()
    out[mixed] = (_nis(m.err, s_cov + m.r) > ks[0]) & (_nis(t_err, t_cov + m.r) > ks[1])
    radius[mixed] = np.sqrt(ks[0] * _spread(s_cov) + ks[1] * _spread(t_cov))
    return out, radius


def fit(cases: dict[str, Cases]) -> tuple | None:
    """The grid's mixture with the smallest mean radius at 10 s and 15 s whose share outside
    is at most max(1 %, the single Gaussian's) for every kind and horizon, or None."""
    kinds = np.unique(np.concatenate([c.kind for c in cases.values()]))
    limits = {}
    for h, c in cases.items():
        out, _ = score(c, None)
        for k in kinds:
            sel = c.kind == k
            limits[h, k] = max(ALPHA, float(out[sel].mean())) if sel.any() else 1.0
    best = None
    for model in itertools.product(WEIGHTS, TURN_FRACTIONS, STRAIGHT_FRACTIONS, MIN_RATES):
        size, ok = 0.0, True
        for h, c in cases.items():
            out, radius = score(c, model)
            for k in kinds:
                sel = c.kind == k
                if sel.any() and out[sel].mean() > limits[h, k] + 1e-12:
                    ok = False
                    break
            if not ok:
                break
            if h in SIZED:
                size += float(radius.sum())
        if ok and (best is None or size < best[0]):
            best = (size, model)
    return None if best is None else best[1]


def summary(cases: dict[str, Cases], model_of) -> dict[int, list[str]]:
    """Per kind, the cells: share outside per horizon and mean radius at 10 s and 15 s.
    ``model_of(h)``: (mask, model) pairs covering the cases of horizon h (a model per
    recording: the held-out folds)."""
    cells: dict[int, list[str]] = defaultdict(list)
    kinds = sorted({int(k) for c in cases.values() for k in c.kind})
    for h in HORIZONS:
        c = cases[h]
        out = np.zeros(len(c.dt), dtype=bool)
        radius = np.zeros(len(c.dt))
        for mask, model in model_of(h):
            o, r = score(c.subset(mask), model)
            out[mask], radius[mask] = o, r
        for k in kinds:
            sel = c.kind == k
            cells[k].append(f"{100 * out[sel].mean():5.2f}%")
            if h in SIZED:
                cells[k].append(f"{radius[sel].mean():7.0f}")
    return cells


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window", type=float, default=TrackingConfig.mixture_window_s,
                    help="tracking.mixture_window_s: the turn rate's window (s)")  # fmt: skip
    args = ap.parse_args()
    cfg = TrackingConfig(mixture_window_s=args.window)
    recs = [r for r in recordings() if r.emitter_type in KIND_NAMES]
    per_rec = {r.name: replay_cases(r, cfg) for r in recs}
    pooled = {h: Cases.merge([per_rec[r.name][h] for r in recs if h in per_rec[r.name]])
              for h in HORIZONS}  # fmt: skip
    fitted = fit(pooled)
    print(f"fitted on every recording (weight, turn fraction, straight fraction, least rate): "
          f"{fitted}")  # fmt: skip
    folds = {}
    for rec in recs:
        others = [per_rec[o.name] for o in recs if o is not rec]
        train = {h: Cases.merge([c[h] for c in others if h in c]) for h in HORIZONS}
        folds[rec.name] = fit(train)
        print(f"  without {rec.name}: {folds[rec.name]}")

    def masks(model_for):
        def of(h):
            owner = np.concatenate([[r.name] * len(per_rec[r.name][h].dt) for r in recs
                                    if h in per_rec[r.name]])  # fmt: skip
            return [(owner == r.name, model_for(r.name)) for r in recs]

        return of

    rows = [
        ("single Gaussian (shipped)", masks(lambda name: None)),
        ("mixture, fitted", masks(lambda name: fitted)),
        ("mixture, held out", masks(lambda name: folds[name])),
    ]
    head = "  ".join(f"{h + ' out':>7}" + (f" {h + ' r m':>8}" if h in SIZED else "")
                     for h in HORIZONS)  # fmt: skip
    print(f"{'kind':<11} {'model':<27} {head}")
    least = np.inf if fitted is None else fitted[3]
    rates = np.abs(np.nan_to_num(pooled["15s"].rate))
    turning = {k: float(np.mean(rates[pooled["15s"].kind == k] >= least)) for k in KIND_NAMES}
    for label, of in rows:
        cells = summary(pooled, of)
        for k, c in cells.items():
            print(f"{KIND_NAMES[k]:<11} {label:<27} " + "  ".join(
                f"{c[i]:>7}" if len(c[i]) < 7 else c[i] for i in range(len(c))))  # fmt: skip
    for k, share in turning.items():
        n = int(np.sum(pooled["15s"].kind == k))
        print(f"{KIND_NAMES[k]}: {n} predictions at 15 s, {100 * share:.0f} % made as mixtures "
              f"(fitted least rate)")  # fmt: skip


if __name__ == "__main__":
    main()
