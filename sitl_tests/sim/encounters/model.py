"""MIT Lincoln Laboratory's uncorrelated encounter models: the parameter file and its sampler.

A model file (``models/*.txt``, em-model-manned-bayes's ``model/`` format, read as its
``em_read.m`` does) holds two Bayesian networks over discretised variables, each section a
``# name`` line and its rows:

- ``labels_initial``: the variables, here G (geographic domain: 1 mainland US, 2 islands,
  3/4 offshore of them, 5 Canada), A (airspace class: 1 B, 2 C, 3 D, 4 other), L (altitude
  layer, ft AGL), v (airspeed, kt), vdot (kt/s), hdot (vertical rate, ft/min), psidot (turn rate,
  deg/s).
- ``G_initial``: the adjacency matrix, row i column j = 1 when i is a parent of j.
- ``r_initial``: the number of bins of each variable.
- ``N_initial``: one line of counts: for each variable in turn an (r_i, q_i) table in column
  order (column-major), q_i the number of parent configurations, the configuration's index
  counting the lowest-numbered parent fastest.
- ``labels_transition`` / ``G_transition`` / ``r_transition`` / ``N_transition``: the same for
  the transition network, whose extra variables ``vdot(t+1)``, ``hdot(t+1)``, ``psidot(t+1)``
  have the static variables and the ``(t)`` values as parents (counts only for those three).
- ``boundaries``: one line per initial variable, its bin edges, ``*`` for a categorical one.
- ``resample_rates``: per variable and second, the probability that a value is drawn again
  within its bin when the bin does not change.

Sampling (the MATLAB's ``dbn_hierarchical_sample``; no Dirichlet prior, as its default): the
initial network in topological order, each variable drawn from its counts given its parents;
then each second the three dynamic variables drawn from the transition network given the current
state. A bin becomes a value uniformly within it, except the bin that straddles zero (vdot in
[-0.25, 0.25] kt/s, hdot in [-250, 250] ft/min, psidot in [-1.5, 1.5] deg/s), which is exactly 0;
a dynamic variable's value is drawn again when its bin changes and, with its resample rate,
within an unchanged bin. A state the transition data never had (about 0.1 % of the rotorcraft's
seconds, none of the fixed-wing's) keeps its bin.
This follows the model's 1.3.0 ``dbn_sample``, which conditions each second on the current
state; the later MATLAB conditions every second on the initial state (it computes the parents'
index once, before its loop), which makes the transition network's ``(t)`` parents inert.
Resampling of L and v is not modelled: in the MATLAB it changes neither the initial state nor
the controls a track is flown with.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

MODELS_DIR = Path(__file__).resolve().parent / "models"

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
FPM_MPS = FT_M / 60.0


@dataclass(frozen=True)
class ModelInfo:
    """A shipped model: its file and what the aircraft is (ADS-B emitter category)."""

    file: str
    kind: str
    emitter_type: int  # ADSB_EMITTER_TYPE: 1 light (< 15 500 lb), 7 rotorcraft


MODELS = {
    "rotorcraft": ModelInfo("uncor_1200only_rotorcraft_v1p2.txt", "rotorcraft", 7),
    "fwse": ModelInfo("uncor_1200exclude_fwse_v1p2.txt", "fixed-wing", 1),
}

_NAMES = {"G": "G", "A": "A", "L": "L", "v": "v",
          r"\dot v": "vdot", r"\dot h": "hdot", r"\dot \psi": "psidot"}  # fmt: skip
DYNAMIC = ("vdot", "hdot", "psidot")


@dataclass(frozen=True, eq=False)  # compared and hashed by identity (it holds arrays)
class Network:
    """One Bayesian network: variable names, parents (ascending indices), bins per variable,
    counts (r_i, q_i) per variable (None where the file gives none) and a topological order."""

    names: tuple[str, ...]
    parents: tuple[tuple[int, ...], ...]
    bins: tuple[int, ...]
    counts: tuple[np.ndarray | None, ...]
    order: tuple[int, ...]

    @cached_property
    def _strides(self) -> tuple[tuple[int, ...], ...]:
        out = []
        for parents in self.parents:
            k = np.cumprod([1, *(self.bins[p] for p in parents)])[:-1]
            out.append(tuple(int(s) for s in k))
        return tuple(out)

    def strides(self, i: int) -> tuple[int, ...]:
        """Multipliers of the parents' 0-based bins in variable i's column index."""
        return self._strides[i]

    def column(self, i: int, x: list[int]) -> int:
        """Column of variable i's table for the 0-based bins ``x`` of all variables."""
        col = 0
        for s, p in zip(self._strides[i], self.parents[i], strict=True):
            col += s * x[p]
        return col


@dataclass(frozen=True, eq=False)
class EncounterModel:
    """A parsed model file (module docstring). Bins are 0-based here (the file's are 1-based)."""

    name: str
    path: Path
    initial: Network
    transition: Network
    edges: tuple[np.ndarray | None, ...]  # per initial variable, None if categorical
    resample_rates: np.ndarray
    temporal: tuple[tuple[int, int], ...]  # (index of x(t), index of x(t+1)) in transition
    zero_bin: tuple[int | None, ...]  # per initial variable: the bin straddling 0, if any

    def index(self, name: str) -> int:
        return self.initial.names.index(name)

    def value(self, i: int, b: int, rng: np.random.Generator) -> float:
        """A value for bin ``b`` of initial variable i: uniform within it, 0 in the zero bin,
        the bin itself (1-based, as the model numbers it) for a categorical variable."""
        edges = self.edges[i]
        if edges is None:
            return float(b + 1)
        if b == self.zero_bin[i]:
            return 0.0
        return float(edges[b] + (edges[b + 1] - edges[b]) * rng.random())


def _toposort(parents: tuple[tuple[int, ...], ...], where: str) -> tuple[int, ...]:
    """Kahn's order, lowest index first among the ready ones (MATLAB's toposort 'stable')."""
    n = len(parents)
    done: list[int] = []
    remaining = set(range(n))
    while remaining:
        ready = [i for i in sorted(remaining) if all(p in done for p in parents[i])]
        if not ready:
            raise ValueError(f"{where}: the network has a cycle")
        done.append(ready[0])
        remaining.remove(ready[0])
    return tuple(done)


def _sections(path: Path) -> dict[str, list[str]]:
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ValueError(f"encounter model {path}: cannot read: {exc}") from None
    out: dict[str, list[str]] = {}
    current = None
    for line in lines:
        line = line.strip()
        if line.startswith("#"):
            current = line[1:].strip()
            out[current] = []
        elif current is not None and line:
            out[current].append(line)
    return out


def _numbers(text: str, where: str) -> np.ndarray:
    try:
        return np.array(text.split(), dtype=float)
    except ValueError:
        raise ValueError(f"{where}: expected numbers, got {text[:60]!r}") from None


def _network(sec: dict[str, list[str]], kind: str, n_static: int, path: Path) -> Network:
    where = f"encounter model {path}"
    for key in (f"labels_{kind}", f"G_{kind}", f"r_{kind}", f"N_{kind}"):
        if key not in sec or not sec[key]:
            raise ValueError(f"{where}: missing section '# {key}'")
    labels = [s.strip().strip('"') for s in sec[f"labels_{kind}"][0].split(",")]
    names = []
    for label in labels:
        base, _, tail = label.partition("(")
        if base.strip() not in _NAMES:
            raise ValueError(f"{where}: unknown variable {label!r} in labels_{kind}")
        names.append(_NAMES[base.strip()] + (f"({tail}" if tail else ""))
    n = len(names)
    rows = sec[f"G_{kind}"]
    if len(rows) != n:
        raise ValueError(f"{where}: G_{kind} has {len(rows)} rows for {n} variables")
    adj = np.array([_numbers(r, f"{where}: G_{kind}") for r in rows])
    if adj.shape != (n, n) or not np.isin(adj, (0, 1)).all():
        raise ValueError(f"{where}: G_{kind} must be a {n}x{n} matrix of 0 and 1")
    parents = tuple(tuple(int(p) for p in np.flatnonzero(adj[:, j])) for j in range(n))
    bins = _numbers(sec[f"r_{kind}"][0], f"{where}: r_{kind}")
    if bins.shape != (n,) or np.any(bins < 1) or np.any(bins != np.round(bins)):
        raise ValueError(f"{where}: r_{kind} must be {n} positive integers")
    r = tuple(int(b) for b in bins)
    flat = _numbers(sec[f"N_{kind}"][0], f"{where}: N_{kind}")
    counts: list[np.ndarray | None] = []
    k = 0
    for i in range(n):
        if i < n_static:
            counts.append(None)
            continue
        q = int(np.prod([r[p] for p in parents[i]]))
        table = flat[k : k + r[i] * q]
        if len(table) < r[i] * q:
            raise ValueError(f"{where}: N_{kind} ends inside variable {names[i]}'s table")
        if np.any(table < 0):
            raise ValueError(f"{where}: N_{kind} has negative counts for {names[i]}")
        counts.append(table.reshape((r[i], q), order="F"))
        k += r[i] * q
    if k != len(flat):
        raise ValueError(f"{where}: N_{kind} has {len(flat)} counts, the tables take {k}")
    return Network(tuple(names), parents, r, tuple(counts), _toposort(parents, where))


def parse_model(path: str | Path, name: str | None = None) -> EncounterModel:
    """Read a model file; ValueError naming the file and the section when it is not one."""
    path = Path(path)
    where = f"encounter model {path}"
    sec = _sections(path)
    initial = _network(sec, "initial", 0, path)
    n = len(initial.names)
    transition = _network(sec, "transition", n, path)
    static = tuple(name.removesuffix("(t)") for name in transition.names[:n])
    if static != initial.names or transition.bins[:n] != initial.bins:
        raise ValueError(f"{where}: the transition network must start with the initial one")
    temporal = []
    for j, label in enumerate(transition.names[n:], start=n):
        base = label.removesuffix("(t+1)")
        if base == label or f"{base}(t)" not in transition.names:
            raise ValueError(f"{where}: transition variable {label!r} has no '(t)' partner")
        temporal.append((transition.names.index(f"{base}(t)"), j))
    rows = sec.get("boundaries", [])
    if len(rows) != n:
        raise ValueError(f"{where}: boundaries must have {n} lines, got {len(rows)}")
    edges: list[np.ndarray | None] = []
    zero: list[int | None] = []
    for i, row in enumerate(rows):
        if row.strip() == "*":
            edges.append(None)
            zero.append(None)
            continue
        e = _numbers(row, f"{where}: boundaries of {initial.names[i]}")
        if len(e) != initial.bins[i] + 1 or np.any(np.diff(e) <= 0):
            raise ValueError(
                f"{where}: boundaries of {initial.names[i]} must be {initial.bins[i] + 1} "
                "increasing edges"
            )
        edges.append(e)
        z = np.flatnonzero((e[:-1] < 0) & (e[1:] > 0))
        zero.append(int(z[0]) if len(z) else None)
    rates = _numbers(sec.get("resample_rates", [""])[0], f"{where}: resample_rates")
    if rates.shape != (n,) or np.any((rates < 0) | (rates > 1)):
        raise ValueError(f"{where}: resample_rates must be {n} probabilities")
    missing = {"G", "A", "L", "v", *DYNAMIC} - set(initial.names)
    if missing:
        raise ValueError(f"{where}: missing variable(s) {sorted(missing)}")
    return EncounterModel(name or path.stem, path, initial, transition, tuple(edges), rates,
                          tuple(temporal), tuple(zero))  # fmt: skip


@cache
def load_model(name: str) -> EncounterModel:
    """A shipped model by its short name (``MODELS``), parsed once per process."""
    if name not in MODELS:
        raise ValueError(f"unknown encounter model {name!r}; shipped: {sorted(MODELS)}")
    return parse_model(MODELS_DIR / MODELS[name].file, name)


def _cdf_rows(counts: np.ndarray) -> list[list[float] | None]:
    """Per column, the cumulative counts as a list (bisect on a list beats a numpy call for
    single draws), None for a column with no count."""
    cum = np.cumsum(counts, axis=0)
    return [list(cum[:, j]) if cum[-1, j] > 0 else None for j in range(counts.shape[1])]


@dataclass
class _Tables:
    """The sampling tables of a model, built once (cumulative counts per column)."""

    initial: list[list[list[float] | None]]
    dynamic: list[list[list[float] | None]]  # per dynamic variable, its (t+1) table


@cache
def _tables(model: EncounterModel) -> _Tables:
    net, trans = model.initial, model.transition
    initial = [_cdf_rows(net.counts[i]) for i in range(len(net.names))]
    dynamic = [_cdf_rows(trans.counts[j]) for _, j in model.temporal]
    return _Tables(initial, dynamic)


def _draw(cdf: list[float], u: float) -> int:
    """The bin whose cumulative interval holds ``u`` times the column's total (a zero-count
    bin is never drawn)."""
    return bisect.bisect_right(cdf, u * cdf[-1])


def _probability(cdf: list[float], b: int) -> float:
    return (cdf[b] - (cdf[b - 1] if b else 0.0)) / cdf[-1]


@dataclass(frozen=True)
class Sequence:
    """One sample of a model: the initial bins and values, and per second the bins and values of
    the dynamic variables (rows t = 0 .. T-1, columns vdot, hdot, psidot in the model's units:
    kt/s, ft/min, deg/s). ``empty_columns`` counts the seconds where the transition network had
    no count for the state reached (the bin is then kept). ``weight``: see ``boost``."""

    initial_bins: dict[str, int]  # 1-based, as the model numbers its bins
    initial_values: dict[str, float]  # G, A categorical; L ft AGL, v kt, vdot, hdot, psidot
    bins: np.ndarray  # (T, 3) 1-based
    values: np.ndarray  # (T, 3)
    empty_columns: int
    weight: float = 1.0


Boost = dict[str, tuple[dict[int, float], float]]


def sample_sequence(model: EncounterModel, rng: np.random.Generator, duration_s: int,
                    preset: dict[str, int] | None = None, boost: Boost | None = None
                    ) -> Sequence:  # fmt: skip
    """Draw the initial network, then ``duration_s`` - 1 transitions (one per second).

    ``preset`` fixes initial variables by name to a 1-based bin (e.g. ``{"A": 4}``); each must
    have all its parents preset too (the MATLAB's ``start``), so that the others are drawn from
    the model's conditional distribution.

    ``boost`` is importance sampling: ``{"L": ({1: 0.5, 2: 0.5}, 0.4)}`` draws L from the model
    with probability 0.6 and otherwise as bin 1 or 2, half and half (bins the model never has
    given the parents' are left out); the sequence's ``weight`` is then the model's probability
    of the bin drawn over this one's (1 without a boost).
    """
    _check(model, preset or {}, boost or {})
    x, weight = _sample_initial(model, rng, preset or {}, boost or {})
    net = model.initial
    values = {name: model.value(i, x[i], rng) for i, name in enumerate(net.names)}
    bins, vals, empty = _sample_transitions(model, rng, x, values, duration_s)
    return Sequence({name: x[i] + 1 for i, name in enumerate(net.names)}, values, bins + 1,
                    vals, empty, weight)  # fmt: skip


def _check(model: EncounterModel, preset: dict[str, int], boost: Boost) -> None:
    net = model.initial
    for name, b in preset.items():
        if name not in net.names:
            raise ValueError(f"preset: {model.name} has no variable {name!r}")
        i = net.names.index(name)
        if not 1 <= int(b) <= net.bins[i]:
            raise ValueError(f"preset {name}={b}: {model.name} has bins 1..{net.bins[i]}")
        if any(net.names[p] not in preset for p in net.parents[i]):
            raise ValueError(f"preset {name}: its parents must be preset too")
    for name, (targets, mix) in boost.items():
        if name not in net.names or name in preset:
            raise ValueError(f"boost: {name!r} is not a drawn variable of {model.name}")
        r = net.bins[net.names.index(name)]
        if not targets or any(not 1 <= b <= r or w <= 0 for b, w in targets.items()):
            raise ValueError(f"boost {name}: bins must be in 1..{r} with positive shares")
        if not 0.0 <= mix < 1.0:
            raise ValueError(f"boost {name}: mix {mix} must be in [0, 1)")


def _sample_initial(model: EncounterModel, rng: np.random.Generator, preset: dict[str, int],
                    boost: Boost) -> tuple[list[int], float]:  # fmt: skip
    """The initial network's 0-based bins in topological order, and the boost's weight."""
    net, tables = model.initial, _tables(model)
    x = [0] * len(net.names)
    weight = 1.0
    for i in net.order:
        name = net.names[i]
        if name in preset:
            x[i] = int(preset[name]) - 1
            continue
        cdf = tables.initial[i][net.column(i, x)]
        if cdf is None:  # a parent configuration the data never had (not reached in practice)
            raise ValueError(f"{model.name}: no count for {name} given its parents' bins")
        if name not in boost:
            x[i] = _draw(cdf, rng.random())
            continue
        shares = {b - 1: w for b, w in boost[name][0].items() if _probability(cdf, b - 1)}
        mix = boost[name][1] if shares else 0.0
        if rng.random() < mix:
            x[i] = _draw(list(np.cumsum([shares.get(b, 0.0) for b in range(len(cdf))])),
                         rng.random())  # fmt: skip
        else:
            x[i] = _draw(cdf, rng.random())
        p = _probability(cdf, x[i])
        boosted = mix * shares.get(x[i], 0.0) / sum(shares.values()) if mix else 0.0
        weight *= p / ((1.0 - mix) * p + boosted)
    return x, weight


def _sample_transitions(model: EncounterModel, rng: np.random.Generator, x: list[int],
                        values: dict[str, float], duration_s: int
                        ) -> tuple[np.ndarray, np.ndarray, int]:  # fmt: skip
    """Per second the dynamic variables' 0-based bins and values (module docstring), and the
    number of seconds without a count for the state reached (its bin then kept)."""
    net, trans, tables = model.initial, model.transition, _tables(model)
    dyn = [t for t, _ in model.temporal]
    nd = len(dyn)
    if duration_s < 1:
        raise ValueError(f"sample: duration_s must be >= 1, got {duration_s}")
    if duration_s == 1:
        return (np.array([[x[t] for t in dyn]]), np.array([[values[net.names[t]] for t in dyn]]),
                0)  # fmt: skip
    # The dynamic state as one index (the first variable fastest) and, per dynamic variable,
    # its (t+1) table's column for every state, with this sample's static parents.
    sizes = [net.bins[t] for t in dyn]
    digits = np.indices(sizes[::-1]).reshape(nd, -1)[::-1]  # digits[m, s]: variable m's bin
    by_state = []
    for k, (_, j) in enumerate(model.temporal):
        col = np.zeros(digits.shape[1], dtype=np.int64)
        for stride, p in zip(trans.strides(j), trans.parents[j], strict=True):
            col += stride * (digits[dyn.index(p)] if p in dyn else x[p])
        by_state.append([tables.dynamic[k][c] for c in col.tolist()])
    place = [int(np.prod(sizes[:m])) for m in range(nd)]
    rates = [float(model.resample_rates[t]) for t in dyn]
    state = [x[t] for t in dyn]
    val = [values[net.names[t]] for t in dyn]
    bins, vals = [state], [val]
    u = rng.random((duration_s, nd, 2)).tolist()  # lists: single draws faster than numpy's
    empty = 0
    for t in range(1, duration_s):
        s = sum(b * m for b, m in zip(state, place, strict=True))
        new, val, ut = state[:], val[:], u[t]
        for k in range(nd):
            cdf = by_state[k][s]
            if cdf is None:
                empty += 1
            else:
                new[k] = bisect.bisect_right(cdf, ut[k][0] * cdf[-1])
            if new[k] != state[k] or ut[k][1] < rates[k]:
                val[k] = model.value(dyn[k], new[k], rng)
        state = new
        bins.append(state)
        vals.append(val)
    return np.array(bins), np.array(vals), empty
