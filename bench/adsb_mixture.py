"""Mixture predictions on real ADS-B: the straight-and-turning mixture (``tracking.mixture``,
companion/traffic/turns.py) beside the single Gaussian the companion uses by default.

    python bench/adsb_mixture.py [--window S] [--family turn|three]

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
``--family three`` scores, instead, a three-component mixture for every track (straight, and a
left and a right coordinated turn at a lateral acceleration; an IMM's model set with fixed
weights).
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
from planner.obstacles import MAX_TURN_RATE_RPS, MixtureObstacle, manoeuvre_variance  # noqa: E402
from tests.adsb_replay import CHI2_2_99, intake_for, recordings, report  # noqa: E402

HORIZONS = ("next", "10s", "15s")
SIZED = ("10s", "15s")
KIND_NAMES = {7: "rotorcraft", 9: "glider", 1: "light", 3: "airliner", 0: "patrol"}
# The grids: (turn weight, turning fraction, straight fraction, least turn rate rad/s) of the
# tracker's mixture; (straight weight, lateral acceleration m/s^2, straight fraction, turning
# fraction) of the three-component one.
GRIDS = {
    "turn": list(itertools.product((0.5, 0.7, 0.8, 0.9, 0.95), (0.2, 0.3, 0.4, 0.5, 0.7, 1.0),
                                   (0.6, 0.8, 1.0), (0.02, 0.05, 0.1))),
    "three": list(itertools.product((0.6, 0.8, 0.9, 0.95), (1.0, 2.0, 3.0, 5.0),
                                    (0.3, 0.5, 0.7, 0.9), (0.3, 0.5, 0.7, 0.9))),
}  # fmt: skip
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


def score(c: Cases, model: tuple | None, family: str = "turn") -> tuple[np.ndarray, np.ndarray]:
    """(outside (n,) bool, radius (n,) m) of each case under the single Gaussian (``model``
    None) or a mixture: ``family`` "turn", the tracker's (weight, turn fraction, straight
    fraction, least rate), or "three" (straight weight, lateral acceleration, straight
    fraction, turning fraction): straight plus a left and a right coordinated turn at that
    acceleration (rate a / speed), for every case."""
    single = _covs(c, 1.0)
    out = _nis(c.err, single + c.r) > CHI2_2_99
    radius = np.sqrt(CHI2_2_99 * _spread(single))
    if model is None:
        return out, radius
    if family == "turn":
        weight, turn, straight, min_rate = model
        mixed = np.nan_to_num(np.abs(c.rate), nan=0.0) >= max(min_rate, 1e-12)
        m = c.subset(mixed)
        parts = [(1.0 - weight, np.zeros(len(m.dt)), straight), (weight, m.rate, turn)]
    else:
        w0, lateral, straight, turn = model
        mixed = np.ones(len(c.dt), dtype=bool)
        m = c
        rate = np.minimum(lateral / np.maximum(np.hypot(*m.vel.T), 5.0), MAX_TURN_RATE_RPS)
        side = 0.5 * (1.0 - w0)
        parts = [(w0, np.zeros(len(m.dt)), straight), (side, rate, turn), (side, -rate, turn)]
    if not mixed.any():
        return out, radius
    covs = [_covs(m, f) for _, _, f in parts]
    spreads = np.array([_spread(cov + m.r) for cov in covs])
    _, ks = mixture_levels(ALPHA, np.array([w for w, _, _ in parts]), spreads, ELLIPSE)
    outside = np.ones(len(m.dt), dtype=bool)
    for (_, rate, _), cov, k in zip(parts, covs, ks, strict=True):
        outside &= _nis(m.err - _arc_offset(m.vel, rate, m.dt), cov + m.r) > k
    out, radius = out.copy(), radius.copy()
    out[mixed] = outside
    radius[mixed] = np.sqrt(sum(k * _spread(cov) for cov, k in zip(covs, ks, strict=True)))
    return out, radius


def fit(cases: dict[str, Cases], family: str = "turn") -> tuple | None:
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
    for model in GRIDS[family]:
        size, ok = 0.0, True
        for h, c in cases.items():
            out, radius = score(c, model, family)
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


def summary(cases: dict[str, Cases], model_of, family: str) -> dict[int, list[str]]:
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
            o, r = score(c.subset(mask), model, family)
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
    ap.add_argument("--family", choices=sorted(GRIDS), default="turn",
                    help="turn: the tracker's mixture; three: straight and two turns, every "
                         "track")  # fmt: skip
    args = ap.parse_args()
    cfg = TrackingConfig(mixture_window_s=args.window)
    recs = [r for r in recordings() if r.emitter_type in KIND_NAMES]
    per_rec = {r.name: replay_cases(r, cfg) for r in recs}
    pooled = {h: Cases.merge([per_rec[r.name][h] for r in recs if h in per_rec[r.name]])
              for h in HORIZONS}  # fmt: skip
    fitted = fit(pooled, args.family)
    fields = {
        "turn": "weight, turn fraction, straight fraction, least rate",
        "three": "straight weight, lateral acceleration, straight fraction, turn fraction",
    }
    print(f"{args.family} mixture fitted on every recording ({fields[args.family]}): {fitted} "
          f"(None: the single Gaussian)")  # fmt: skip
    folds = {}
    for rec in recs:
        others = [per_rec[o.name] for o in recs if o is not rec]
        train = {h: Cases.merge([c[h] for c in others if h in c]) for h in HORIZONS}
        folds[rec.name] = fit(train, args.family)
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
    least = np.inf if fitted is None else fitted[3] if args.family == "turn" else -np.inf
    rates = np.abs(np.nan_to_num(pooled["15s"].rate, nan=-1.0))
    turning = {k: float(np.mean(rates[pooled["15s"].kind == k] >= least)) for k in KIND_NAMES}
    for label, of in rows:
        cells = summary(pooled, of, args.family)
        for k, c in cells.items():
            print(f"{KIND_NAMES[k]:<11} {label:<27} " + "  ".join(
                f"{c[i]:>7}" if len(c[i]) < 7 else c[i] for i in range(len(c))))  # fmt: skip
    for k, share in turning.items():
        n = int(np.sum(pooled["15s"].kind == k))
        print(f"{KIND_NAMES[k]}: {n} predictions at 15 s, {100 * share:.0f} % made as mixtures "
              f"(fitted least rate)")  # fmt: skip


if __name__ == "__main__":
    main()
