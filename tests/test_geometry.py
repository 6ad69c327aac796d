"""Exact segment / point vs grown-ellipse tests, checked against dense brute force."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.geometry import point_distance_to_ellipse, segment_hits_ellipse


def _random_ellipse(rng):
    """Random shapes, including very elongated ones with thin tips."""
    axes = np.array([rng.uniform(0.05, 2.0), rng.uniform(0.005, 0.6)])
    th = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return rng.uniform(-1, 1, 2), rot @ np.diag(axes**2) @ rot.T


def _brute_distance(a, b, mean, shape, n_seg=3001, n_ell=6001):
    """Distance from a dense sampling of the segment to a dense sampling of the ellipse."""
    s = np.linspace(0.0, 1.0, n_seg)[:, None]
    pts = a + s * (b - a)
    d = pts - mean
    q = np.einsum("ij,jk,ik->i", d, np.linalg.inv(shape), d)
    if np.any(q <= 1.0):
        return 0.0, True
    th = np.linspace(0.0, 2 * np.pi, n_ell)
    ring = mean + np.stack([np.cos(th), np.sin(th)], 1) @ np.linalg.cholesky(shape).T
    return float(cKDTree(ring).query(pts)[0].min()), False


@pytest.mark.parametrize("seed", range(2))
def test_segment_check_agrees_with_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    disagreements = 0
    for _ in range(300):
        mean, shape = _random_ellipse(rng)
        a, b = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        r = 0.0 if rng.random() < 0.4 else rng.uniform(0.0, 1.0)
        hit = segment_hits_ellipse(a, b, mean, shape, r)
        dist, sample_inside = _brute_distance(a, b, mean, shape)
        if sample_inside:
            # A sample point inside the ellipse: the exact test must never call the edge free.
            assert hit
            continue
        # Dense sampling overestimates the distance by at most the sampling spacing.
        spacing = np.linalg.norm(b - a) / 3000 + 2 * np.pi * np.sqrt(shape.trace()) / 6000
        if abs(dist - r) > spacing:
            disagreements += hit != (dist <= r)
    assert disagreements == 0


def test_thin_corner_is_not_missed():
    """A segment that clips only the very tip of a needle-thin ellipse is caught exactly."""
    shape = np.diag([4.0, 1e-6])  # semi-axes 2 and 0.001
    mean = np.zeros(2)
    assert segment_hits_ellipse(np.array([1.9999, -5]), np.array([1.9999, 5]), mean, shape, 0.0)
    assert not segment_hits_ellipse(np.array([2.0001, -5]), np.array([2.0001, 5]), mean, shape, 0.0)


def test_radius_above_the_tip_of_an_elongated_ellipse():
    """The point r above the tip lies within r of the ellipse, though outside the axis-grown one."""
    shape = np.diag([4.0, 0.01])  # semi-axes 2 (x), 0.1 (y)
    tip_above = np.array([2.0, 0.5])
    d = point_distance_to_ellipse(tip_above, np.zeros(2), shape)
    assert d < 0.5
    grown = np.diag([2.5**2, 0.6**2])  # both semi-axes grown by r = 0.5
    assert tip_above @ np.linalg.inv(grown) @ tip_above > 1.0  # outside the naive superset
    assert segment_hits_ellipse(tip_above, tip_above + [0.01, 0], np.zeros(2), shape, 0.5)


def test_point_distance_matches_closed_form_for_a_circle():
    rng = np.random.default_rng(7)
    for _ in range(200):
        c, rad = rng.uniform(-2, 2, 2), rng.uniform(0.1, 2)
        p = rng.uniform(-5, 5, 2)
        expected = max(0.0, np.linalg.norm(p - c) - rad)
        assert point_distance_to_ellipse(p, c, np.eye(2) * rad**2) == pytest.approx(
            expected, abs=1e-9
        )
