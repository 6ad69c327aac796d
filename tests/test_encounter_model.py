"""The encounter models' parser and sampler (sitl_tests/sim/encounters/model.py).

The parser is held to the files' own arithmetic: in the fully connected initial network every
variable's column totals are its parent's table (the whole 183 145 counts, in column order), and
the three transition tables agree on the parents they share. The sampler is held to the tables
by chi-square goodness of fit (seeded), and the same test rejects a sampler fed a table with two
bins swapped.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chisquare

from sitl_tests.sim.encounters.model import MODELS, load_model, parse_model, sample_sequence

NAMES = ("G", "A", "L", "v", "vdot", "hdot", "psidot")


@pytest.fixture(params=sorted(MODELS))
def model(request):
    return load_model(request.param)


def test_both_shipped_models_parse_with_their_variables_bins_and_tables(model):
    net = model.initial
    assert net.names == NAMES and net.bins == (5, 4, 4, 8, 5, 7, 7)
    assert net.order == tuple(range(7))
    assert all(net.parents[i] == tuple(range(i)) for i in range(7))  # fully connected
    assert [c.shape for c in net.counts] == [(5, 1), (4, 5), (4, 20), (8, 80), (5, 640),
                                             (7, 3200), (7, 22400)]  # fmt: skip
    trans = model.transition
    assert trans.names[7:] == ("vdot(t+1)", "hdot(t+1)", "psidot(t+1)")
    assert model.temporal == ((4, 7), (5, 8), (6, 9))
    assert [trans.names[p] for p in trans.parents[8]] == ["A", "L", "vdot(t)", "hdot(t)",
                                                          "psidot(t)"]  # fmt: skip
    assert [trans.counts[j].shape for j in (7, 8, 9)] == [(5, 7840), (7, 3920), (7, 1120)]
    assert model.edges[0] is None and model.edges[1] is None
    np.testing.assert_array_equal(model.edges[2], [50, 500, 1200, 3000, 5000])
    np.testing.assert_array_equal(model.edges[3], [0, 30, 60, 90, 120, 140, 165, 250, 300])
    np.testing.assert_array_equal(model.edges[5], [-2000, -1250, -750, -250, 250, 750, 1250,
                                                   2000])  # fmt: skip
    assert model.zero_bin == (None, None, None, None, 2, 3, 3)
    assert model.resample_rates[:2].tolist() == [0.0, 0.0] and 0 < model.resample_rates[6] < 1
    for table in (*net.counts, *trans.counts[7:]):
        total = table.sum(axis=0)
        seen = total > 0
        np.testing.assert_allclose((table[:, seen] / total[seen]).sum(axis=0), 1.0)
        assert seen.mean() > 0.05


def test_the_tables_are_read_in_the_files_column_order(model):
    net = model.initial
    for i in range(1, 7):  # child column totals = the parent's counts, configuration by config
        joint = net.counts[i - 1].T.reshape(-1, order="F")
        np.testing.assert_array_equal(net.counts[i].sum(axis=0), joint)
    trans = model.transition

    def shared(j: int, keep: list[str]) -> np.ndarray:
        names = [trans.names[p] for p in trans.parents[j]]
        shape = [trans.bins[p] for p in trans.parents[j]]
        table = trans.counts[j].sum(axis=0).reshape(shape, order="F")
        table = table.sum(axis=tuple(k for k, n in enumerate(names) if n not in keep))
        return table

    common = ["L", "vdot(t)", "hdot(t)", "psidot(t)"]
    np.testing.assert_array_equal(shared(7, common), shared(8, common))
    np.testing.assert_array_equal(shared(7, ["L", "v", "vdot(t)", "psidot(t)"]),
                                  shared(9, ["L", "v", "vdot(t)", "psidot(t)"]))  # fmt: skip


@pytest.mark.parametrize(
    "edit, section",
    [
        (lambda t: t.replace("# r_initial\n5 4 4", "# r_initial\n5 4 5"), "N_initial"),
        (lambda t: t.replace("0 1 1 1 1 1 1", "0 1 2 1 1 1 1", 1), "G_initial"),
        (lambda t: t.replace("# resample_rates", "# resample_rate"), "resample_rate"),
        (lambda t: t.replace("50 500 1200 3000 5000", "50 500 1200 3000"), "boundaries of L"),
    ],
)
def test_a_malformed_file_is_refused_naming_it_and_its_section(tmp_path, edit, section):
    text = (load_model("rotorcraft").path).read_text()
    bad = tmp_path / "bad.txt"
    bad.write_text(edit(text))
    with pytest.raises(ValueError, match=section) as err:
        parse_model(bad)
    assert "bad.txt" in str(err.value)


def _marginal(model, name: str) -> np.ndarray:
    i = model.initial.names.index(name)
    p = model.initial.counts[i].sum(axis=1)
    return p / p.sum()


def _chi2_p(observed: np.ndarray, probs: np.ndarray) -> float:
    expected = probs * observed.sum()
    keep = expected >= 5
    obs = np.append(observed[keep], observed[~keep].sum())
    exp = np.append(expected[keep], expected[~keep].sum())
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    return float(chisquare(obs, exp * obs.sum() / exp.sum()).pvalue)


def _initial_counts(model, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    bins = np.array([[s.initial_bins[k] for k in NAMES]
                     for s in (sample_sequence(model, rng, 1) for _ in range(n))])  # fmt: skip
    return {k: np.bincount(bins[:, i] - 1, minlength=model.initial.bins[i])
            for i, k in enumerate(NAMES)}  # fmt: skip


def test_sampled_initial_states_fit_the_models_marginals_and_a_wrong_table_is_caught():
    model = load_model("rotorcraft")
    counts = _initial_counts(model, 10_000, seed=1)
    for name in ("A", "L", "v", "vdot", "hdot", "psidot"):
        assert _chi2_p(counts[name], _marginal(model, name)) > 1e-3, name
    # The same check on a sampler whose altitude table has its layers 1 and 2 swapped.
    net = model.initial
    swapped = net.counts[2][[1, 0, 2, 3]]
    wrong_net = dataclasses.replace(net, counts=(*net.counts[:2], swapped, *net.counts[3:]))
    wrong = dataclasses.replace(model, initial=wrong_net)
    assert _chi2_p(_initial_counts(wrong, 2_000, seed=1)["L"], _marginal(model, "L")) < 1e-6


def test_one_transition_fits_the_transition_tables_column():
    model = load_model("fwse")
    start = {"G": 1, "A": 4, "L": 2, "v": 4, "vdot": 3, "hdot": 4, "psidot": 4}
    rng = np.random.default_rng(2)
    nxt = np.array([sample_sequence(model, rng, 2, preset=start).bins[1] for _ in range(3000)])
    trans = model.transition
    x = [start[k] - 1 for k in NAMES] + [0, 0, 0]
    for k, j in enumerate((7, 8, 9)):
        column = trans.counts[j][:, trans.column(j, x)]
        observed = np.bincount(nxt[:, k] - 1, minlength=trans.bins[j])
        assert _chi2_p(observed, column / column.sum()) > 1e-3, trans.names[j]


def test_values_lie_in_their_bins_zero_bins_are_zero_and_resampling_keeps_its_rate():
    model = load_model("rotorcraft")
    rng = np.random.default_rng(3)
    kept = redrawn = 0
    for _ in range(300):
        seq = sample_sequence(model, rng, 120)
        for name, i in (("L", 2), ("v", 3)):
            edges = model.edges[i]
            b = seq.initial_bins[name]
            assert edges[b - 1] <= seq.initial_values[name] <= edges[b]
        for k, i in enumerate((4, 5, 6)):
            edges, b, v = model.edges[i], seq.bins[:, k], seq.values[:, k]
            zero = b - 1 == model.zero_bin[i]
            assert np.all(v[zero] == 0.0)
            assert np.all((edges[b - 1] <= v) & (v <= edges[b]) | zero)
            if i == 6:  # psidot: a value drawn again within an unchanged non-zero bin
                same = (b[1:] == b[:-1]) & ~zero[1:]
                kept += int(same.sum())
                redrawn += int((same & (v[1:] != v[:-1])).sum())
    rate = model.resample_rates[6]
    assert abs(redrawn / kept - rate) < 4 * np.sqrt(rate * (1 - rate) / kept)


def test_a_boost_draws_its_bins_more_often_and_its_weight_undoes_it():
    model = load_model("fwse")
    rng = np.random.default_rng(4)
    n = 10_000
    seqs = [sample_sequence(model, rng, 1, boost={"L": ({1: 0.5, 2: 0.5}, 0.5)})
            for _ in range(n)]  # fmt: skip
    layer = np.array([s.initial_bins["L"] for s in seqs])
    w = np.array([s.weight for s in seqs])
    p = _marginal(model, "L")
    assert np.mean(layer == 1) > 10 * p[0]  # drawn far more often than the model has it
    for b in range(1, 5):  # weighted, the model's share (within 4 standard errors)
        share = np.sum(w * (layer == b)) / n
        se = np.std(w * (layer == b)) / np.sqrt(n)
        assert abs(share - p[b - 1]) < 4 * se + 1e-3, b


def test_preset_and_boost_errors_are_named():
    model = load_model("rotorcraft")
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="parents must be preset"):
        sample_sequence(model, rng, 1, preset={"L": 1})
    with pytest.raises(ValueError, match="bins 1..4"):
        sample_sequence(model, rng, 1, preset={"G": 1, "A": 5})
    with pytest.raises(ValueError, match="no variable 'X'"):
        sample_sequence(model, rng, 1, preset={"X": 1})
    with pytest.raises(ValueError, match="mix"):
        sample_sequence(model, rng, 1, boost={"L": ({1: 1.0}, 1.0)})
    with pytest.raises(ValueError, match="unknown encounter model"):
        load_model("glider")
