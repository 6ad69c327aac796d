"""The field's metrics from the sim's truth, and the weighted ratios with their intervals.

Separations are computed on the truth's tracks (ENU metres, every 0.1 sim s while the ownship is
armed), each straight between two records, exactly per segment (``closest_approach`` of the
pairing does the same for the horizontal miss distance):

- NMAC: some instant with the horizontal distance under 500 ft and the vertical under 100 ft;
- LoWC (loss of well-clear for small UAS, the ASTM F3442 / RTCA DO-365B values): under 2000 ft
  horizontally and 250 ft vertically at the same instant;
- loss of the protected radius: under the companion's ``planning.protected_radius_m``
  horizontally (its protected radius is horizontal), at any height;
- the miss distances: the least horizontal distance, the vertical distance at that instant.

Ratios (``weighted_ratio``): sum of weight x event equipped over the same sum unequipped, each
encounter counted with its importance weight (``sitl_tests.sim.encounters``: weights are
relative within one model's set). The interval is a paired bootstrap over encounters (both
flights of an encounter resampled together, within each model's set when several are pooled):
the percentile interval of the ratio over ``n_boot`` resamples, which keeps the pairing and the
weights' spread and asks nothing of the ratio's distribution. A resample whose denominator is
zero has no ratio: it is counted as an infinite one (the interval's top is then infinite when
more than 2.5 % of them are). The bootstrap of a count of zero is a point (no resample has an
event), so when either count is zero the interval is the exact one of the discordant pairs
instead (no encounter then has the event in both flights: Clopper-Pearson on the equipped
share of the encounters with an event, turned into a ratio p / (1 - p); unweighted): 0 equipped
NMACs against 7 unequipped ones is a ratio of 0 with an interval up to 0.70, not 0-0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

FT_M = 0.3048
NMAC_M = (500 * FT_M, 100 * FT_M)
LOWC_M = (2000 * FT_M, 250 * FT_M)


@dataclass(frozen=True)
class Separation:
    """The closest approach of one intruder over a flight (metres, sim seconds)."""

    hmd_m: float  # least horizontal distance
    vmd_m: float  # vertical distance then (intruder above ownship)
    t_s: float  # its time
    nmac: bool
    lowc: bool
    loss_radius: bool


def truth_arrays(truth: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(t_s, ownship ENU (N, 3), armed (N,), {intruder id: ENU (N, 3), NaN where absent})."""
    t = np.array([r["t_sim_s"] for r in truth], float)
    own = np.array([r["ownship"]["enu_m"] for r in truth], float).reshape(-1, 3)
    armed = np.array([bool(r["ownship"].get("armed")) for r in truth])
    ids = sorted({k for r in truth for k in r["intruders"]})
    intruders = {}
    for k in ids:
        pos = np.full((len(truth), 3), np.nan)
        for i, r in enumerate(truth):
            if k in r["intruders"]:
                pos[i] = r["intruders"][k]["enu_m"]
        intruders[k] = pos
    return t, own, armed, intruders


def _inside(r0: np.ndarray, dr: np.ndarray, h_m: float, v_m: float) -> np.ndarray:
    """Per segment (relative position r0 + tau dr, tau in [0, 1]): is there a tau at which
    the horizontal distance is under h_m and the vertical under v_m at once?"""
    a = dr[:, 0] ** 2 + dr[:, 1] ** 2
    b = 2.0 * (r0[:, 0] * dr[:, 0] + r0[:, 1] * dr[:, 1])
    c = r0[:, 0] ** 2 + r0[:, 1] ** 2 - h_m * h_m
    lo, hi = np.zeros(len(r0)), np.ones(len(r0))
    disc = b * b - 4.0 * a * c
    moving = a > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.where(disc > 0, disc, 0.0))
        h_lo = np.where(moving, (-b - root) / (2.0 * a), np.where(c < 0, 0.0, np.inf))
        h_hi = np.where(moving, (-b + root) / (2.0 * a), np.where(c < 0, 1.0, -np.inf))
        h_lo = np.where(moving & (disc <= 0), np.inf, h_lo)
        z0, dz = r0[:, 2], dr[:, 2]
        v_a, v_b = (-v_m - z0) / dz, (v_m - z0) / dz
    level = np.abs(z0) < v_m  # where dz = 0: inside throughout, or never
    v_lo = np.where(dz != 0, np.minimum(v_a, v_b), np.where(level, -np.inf, np.inf))
    v_hi = np.where(dz != 0, np.maximum(v_a, v_b), np.where(level, np.inf, -np.inf))
    start = np.maximum.reduce([lo, h_lo, v_lo])
    end = np.minimum.reduce([hi, h_hi, v_hi])
    return start < end


def separation(t_s: np.ndarray, own: np.ndarray, intr: np.ndarray, armed: np.ndarray,
               radius_m: float) -> Separation | None:  # fmt: skip
    """The closest approach of ``intr`` to ``own`` over the segments whose two records have the
    ownship armed and the intruder present; None if there is none."""
    ok = armed & np.all(np.isfinite(intr), axis=1)
    seg = ok[:-1] & ok[1:]
    if not seg.any():
        return None
    rel = intr - own
    r0, dr = rel[:-1][seg], np.diff(rel, axis=0)[seg]
    t0, dt = t_s[:-1][seg], np.diff(t_s)[seg]
    dd = dr[:, 0] ** 2 + dr[:, 1] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(dd > 0, np.clip(-(r0[:, 0] * dr[:, 0] + r0[:, 1] * dr[:, 1]) / dd, 0, 1), 0)
    closest = r0 + tau[:, None] * dr
    d2 = closest[:, 0] ** 2 + closest[:, 1] ** 2
    k = int(np.argmin(d2))
    return Separation(
        float(np.sqrt(d2[k])), float(closest[k, 2]), float(t0[k] + tau[k] * dt[k]),
        bool(_inside(r0, dr, *NMAC_M).any()), bool(_inside(r0, dr, *LOWC_M).any()),
        bool(_inside(r0, dr, radius_m, np.inf).any()),
    )  # fmt: skip


def flown_m(own: np.ndarray, armed: np.ndarray) -> float:
    """Horizontal distance flown while armed (m)."""
    p = own[armed, :2]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def goal_time_s(t_s: np.ndarray, own: np.ndarray, goal_enu_m: Sequence[float],
                reach_m: float) -> float | None:  # fmt: skip
    """Sim time the ownship first came within ``reach_m`` of the goal (horizontally), or None."""
    near = np.flatnonzero(np.hypot(*(own[:, :2] - np.asarray(goal_enu_m)).T) <= reach_m)
    return float(t_s[near[0]]) if near.size else None


def no_route_s(events: list[dict]) -> float:
    """Vehicle seconds from each "no route" to the next checked upload (or the flight's end)."""
    total, since, last = 0.0, None, 0.0
    for e in events:
        t = e.get("t_vehicle_s")
        if t is None:
            continue
        if e["event"] == "no_path" and since is None:
            since = t
        elif e["event"] == "upload" and e.get("checked") and since is not None:
            total, since = total + t - since, None
        last = t
    return total + (last - since if since is not None else 0.0)


def closest_approaches(truth: list[dict]) -> dict[str, tuple[float, float]]:
    """Per intruder of a demo truth file's records, its closest horizontal approach while
    armed: (distance m, sim s)."""
    best: dict[str, tuple[float, float]] = {}
    for r in truth:
        if not r["ownship"].get("armed"):
            continue
        own = np.asarray(r["ownship"]["enu_m"][:2])
        for tid, intr in r["intruders"].items():
            d = float(np.hypot(*(np.asarray(intr["enu_m"][:2]) - own)))
            if d < best.get(tid, (np.inf, 0.0))[0]:
                best[tid] = (d, r["t_sim_s"])
    return best


@dataclass(frozen=True)
class Ratio:
    """A weighted ratio, its bootstrap interval, and the counts behind it."""

    value: float
    low: float
    high: float
    n_equipped: int  # encounters with the event, equipped
    n_unequipped: int
    w_equipped: float  # their summed weights
    w_unequipped: float
    n: int  # encounters

    def text(self) -> str:
        if not np.isfinite(self.value):
            return f"- ({self.n_equipped}/{self.n} vs {self.n_unequipped}/{self.n})"
        return (f"{self.value:.3f} ({self.low:.3f}-{self.high:.3f}); {self.n_equipped}/{self.n} "
                f"vs {self.n_unequipped}/{self.n}")  # fmt: skip


def _ratio(w: np.ndarray, num: np.ndarray, den: np.ndarray) -> float:
    d = float(np.dot(w, den))
    return float(np.dot(w, num)) / d if d > 0 else np.inf


def weighted_ratio(weights: Sequence[float], equipped: Sequence[bool], unequipped: Sequence[bool],
                   strata: Sequence[str] | None = None, n_boot: int = 2000,
                   seed: int = 0) -> Ratio:  # fmt: skip
    """sum w equipped / sum w unequipped with its 95 % paired-bootstrap interval (module
    docstring); ``strata`` (e.g. the model of each encounter) are resampled each on its own."""
    w = np.asarray(weights, float)
    eq, un = np.asarray(equipped, float), np.asarray(unequipped, float)
    n = len(w)
    value = _ratio(w, eq, un) if n else np.inf
    if not n:
        return Ratio(np.inf, np.nan, np.nan, 0, 0, 0.0, 0.0, 0)
    groups = [np.arange(n)] if strata is None else [
        np.flatnonzero(np.asarray(strata) == s) for s in sorted(set(strata))]  # fmt: skip
    rng = np.random.default_rng(seed)
    boots = np.empty(n_boot)
    for b in range(n_boot):
        idx = np.concatenate([g[rng.integers(0, len(g), len(g))] for g in groups])
        boots[b] = _ratio(w[idx], eq[idx], un[idx])
    low, high = (
        np.quantile(boots, [0.025, 0.975], method="inverted_cdf") if n_boot else (np.nan, np.nan)
    )
    if n_boot and (eq.sum() == 0) != (un.sum() == 0):  # a zero count: no pair has both
        low, high = count_ratio_ci(int(eq.sum()), int(un.sum()))
    return Ratio(value, float(low), float(high), int(eq.sum()), int(un.sum()),
                 float(np.dot(w, eq)), float(np.dot(w, un)), n)  # fmt: skip


def count_ratio_ci(n_equipped: int, n_unequipped: int) -> tuple[float, float]:
    """The exact 95 % interval of a ratio of two counts of events in different encounters,
    conditional on their sum (module docstring); (nan, nan) when both are zero."""
    total = n_equipped + n_unequipped
    if total == 0:
        return np.nan, np.nan
    ci = binomtest(n_equipped, total).proportion_ci(0.95, method="exact")
    return tuple(p / (1.0 - p) if p < 1.0 else np.inf for p in (ci.low, ci.high))


def weighted_mean_ci(weights: Sequence[float], x: Sequence[float], n_boot: int = 2000,
                     seed: int = 0) -> tuple[float, float, float]:  # fmt: skip
    """The weighted mean of ``x`` and its 95 % bootstrap interval (NaN for an empty x)."""
    w, v = np.asarray(weights, float), np.asarray(x, float)
    if not len(v):
        return np.nan, np.nan, np.nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(v), (n_boot, len(v)))
    boots = (w[idx] * v[idx]).sum(axis=1) / w[idx].sum(axis=1)
    low, high = np.quantile(boots, [0.025, 0.975], method="inverted_cdf")
    return float(np.dot(w, v) / w.sum()), float(low), float(high)
