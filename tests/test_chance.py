"""Risk domains (Eqs. 6-10): the chi-square ellipse and the half-plane model, by name."""

import numpy as np
import pytest
from scipy.stats import chi2

from planner.chance import (
    RISK_MODELS,
    allocate_risk,
    chi2_threshold,
    mahalanobis_sq,
    risk_model_named,
)

ELLIPSE, HALFPLANE = risk_model_named("ellipse"), risk_model_named("halfplane")


@pytest.mark.parametrize("alpha", [0.5, 0.2, 0.05, 0.01, 1e-4, 1e-8])
def test_two_dof_threshold_is_minus_two_log_alpha(alpha):
    """Eq. 7: F(x, 2) = 1 - exp(-x / 2), so F^-1(1 - alpha, 2) = -2 ln alpha."""
    assert chi2_threshold(alpha, 2) == pytest.approx(-2.0 * np.log(alpha), rel=1e-12)


def test_threshold_gives_probability_alpha_outside():
    rng = np.random.default_rng(0)
    cov = np.array([[2.0, 0.7], [0.7, 0.5]])
    x = rng.multivariate_normal([1.0, -2.0], cov, size=200_000)
    outside = mahalanobis_sq(x, np.array([1.0, -2.0]), cov) > chi2_threshold(0.05)
    assert outside.mean() == pytest.approx(0.05, abs=0.003)
    assert chi2_threshold(0.05, 3) == pytest.approx(chi2.ppf(0.95, 3))


def test_bonferroni_allocation():
    assert allocate_risk(0.2, [None] * 4) == pytest.approx([0.05] * 4)  # Eq. 10
    assert allocate_risk(0.2, [0.1, None, None]) == pytest.approx([0.1, 0.05, 0.05])
    assert allocate_risk(None, [0.05, 0.01]) == pytest.approx([0.05, 0.01])
    with pytest.raises(ValueError, match="delta is required"):
        allocate_risk(None, [0.05, None])
    with pytest.raises(ValueError, match="sum to"):
        allocate_risk(0.1, [0.1, None])
    with pytest.raises(ValueError, match="alpha"):
        chi2_threshold(1.5)


@pytest.mark.parametrize("alpha", [0.2, 0.05, 1e-3, 1e-6])
def test_halfplane_threshold_and_its_inverse(alpha):
    from scipy.stats import norm

    k = HALFPLANE.threshold(alpha)
    assert k == pytest.approx(norm.ppf(1.0 - alpha) ** 2, rel=1e-9)
    assert k < ELLIPSE.threshold(alpha)  # the tighter domain
    assert ELLIPSE.threshold(alpha) == chi2_threshold(alpha, 2)  # Eq. 9
    for model in RISK_MODELS.values():
        assert model.level(model.threshold(alpha)) == pytest.approx(alpha, rel=1e-9)


def test_halfplane_domain_bounds_the_risk_at_each_point_by_alpha():
    # A point just outside the half-plane domain grown by r, in several directions: the
    # probability that the obstacle lies within r of it is at most alpha (by Monte Carlo). Along
    # the major axis it is several times what the chi-square ellipse's point has: the tightening.
    rng = np.random.default_rng(3)
    alpha, r, n_samples = 0.05, 1.0, 400_000
    cov = np.array([[4.0, 1.2], [1.2, 1.0]])
    x = rng.multivariate_normal([0.0, 0.0], cov, size=n_samples)
    k = HALFPLANE.threshold(alpha)
    for theta in np.linspace(0.0, np.pi, 7):
        n = np.array([np.cos(theta), np.sin(theta)])
        # The grown domain's support point in direction n: k Sigma n / sqrt(n^T k Sigma n) + r n.
        p = k * cov @ n / np.sqrt(n @ (k * cov) @ n) + (r + 1e-6) * n
        near = np.linalg.norm(x - p, axis=1) <= r
        assert near.mean() <= alpha + 4 * np.sqrt(alpha / n_samples), theta
    w, v = np.linalg.eigh(cov)
    at = {}
    for model in ("halfplane", "ellipse"):
        p = (np.sqrt(RISK_MODELS[model].threshold(alpha) * w[1]) + r) * v[:, 1]
        at[model] = np.mean(np.linalg.norm(x - p, axis=1) <= r)
    assert at["halfplane"] > 4 * at["ellipse"] and at["halfplane"] > 0.4 * alpha


def test_unknown_risk_model_and_alpha_beyond_half_are_refused():
    with pytest.raises(ValueError, match="risk model must be one of ellipse, halfplane"):
        risk_model_named("disk")
    with pytest.raises(ValueError, match=r"\(0, 0.5\) for the half-plane"):
        HALFPLANE.threshold(0.6)
    with pytest.raises(ValueError, match=r"\(0, 1\) for the ellipse"):
        ELLIPSE.threshold(np.array([0.05, 1.0]))


def test_each_model_owns_its_alpha_limit_and_its_level_there_is_the_mean_alone():
    assert (ELLIPSE.alpha_limit, HALFPLANE.alpha_limit) == (1.0, 0.5)
    for model in RISK_MODELS.values():
        assert model.level(0.0) == pytest.approx(model.alpha_limit)  # k = 0: the mean itself
        assert model.admits([1e-6, 0.999 * model.alpha_limit])
        assert not model.admits([0.01, model.alpha_limit]) and not model.admits(0.0)


def test_thresholds_of_several_components_at_their_own_levels_at_once():
    # Per-component risk levels (an obstacle's mixture components): one call, one k each.
    alphas = np.array([0.01, 0.05, 0.2])
    for model in RISK_MODELS.values():
        ks = model.threshold(alphas)
        assert ks.shape == (3,) and np.all(np.diff(ks) < 0)  # more risk, a smaller domain
        assert ks == pytest.approx([model.threshold(float(a)) for a in alphas], rel=1e-15)
