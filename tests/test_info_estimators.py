"""The k-NN estimators: exact formulas (against a plain O(N^2) reference), known Gaussians, ties, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import digamma

from harness.info import entropy_kl, mi_ksg


def reference_entropy(x, k):
    x = x.reshape(len(x), -1)
    n, d = x.shape
    eps = []
    for i in range(n):
        dist = sorted(np.max(np.abs(x[j] - x[i])) for j in range(n) if j != i)
        eps.append(dist[k - 1])
    return digamma(n) - digamma(k) + d * np.log(2) + d / n * np.sum(np.log(eps))


def reference_mi(x, y, k):
    x, y = x.reshape(len(x), -1), y.reshape(len(y), -1)
    n = len(x)
    total = 0.0
    for i in range(n):
        dx = np.max(np.abs(x - x[i]), axis=1)
        dy = np.max(np.abs(y - y[i]), axis=1)
        joint = np.delete(np.maximum(dx, dy), i)
        eps = np.sort(joint)[k - 1]
        n_x = np.sum(np.delete(dx, i) < eps)
        n_y = np.sum(np.delete(dy, i) < eps)
        total += digamma(n_x + 1) + digamma(n_y + 1)
    return digamma(k) + digamma(n) - total / n


@pytest.mark.parametrize(("n", "dx", "dy", "k"), [(30, 1, 1, 5), (29, 7, 7, 5), (60, 3, 2, 3), (200, 2, 5, 8),
                                                    (12, 4, 1, 1), (40, 2, 2, 7)])
def test_agrees_with_plain_reference_to_1e_10(n, dx, dy, k):
    """k = 7 is the largest the neighbour search keeps in registers, k = 8 the general path."""
    rng = np.random.default_rng(n * 100 + dx)
    x = rng.normal(size=(n, dx))
    y = x[:, :1] * 0.5 + rng.normal(size=(n, dy))
    assert abs(entropy_kl(x, k) - reference_entropy(x, k)) < 1e-10
    assert abs(mi_ksg(x, y, k) - reference_mi(x, y, k)) < 1e-10


def test_one_dimensional_inputs_equal_column_inputs():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=40), rng.normal(size=40)
    assert entropy_kl(x) == entropy_kl(x[:, None])
    assert mi_ksg(x, y) == mi_ksg(x[:, None], y[:, None])


# Tolerances from the estimators' known bias at N = 2000, k = 5, measured over 25 seeds: Kozachenko-Leonenko
# on this correlated Gaussian is off by -0.003 (sd 0.016) at d = 1, -0.014 (0.026) at d = 2 and -0.05..-0.07
# (0.03-0.04) at d = 3..7. The test averages 4 independent draws and allows |bias| + 3 sd / 2.
# KSG's error for a moderate MI (0.22 nats) is within 0.02 at d <= 3 and 0.075 up to d = 7.
@pytest.mark.parametrize("d", range(1, 8))
def test_entropy_of_correlated_gaussian(d):
    cov = np.full((d, d), 0.5) + 0.5 * np.eye(d)
    true = 0.5 * np.log((2 * np.pi * np.e) ** d * np.linalg.det(cov))
    estimates = [entropy_kl(np.random.default_rng([d, draw]).multivariate_normal(np.zeros(d), cov, size=2000))
                 for draw in range(4)]
    assert abs(np.mean(estimates) - true) < {1: 0.04, 2: 0.06}.get(d, 0.12)


@pytest.mark.parametrize("d", range(1, 8))
def test_mutual_information_of_correlated_gaussian(d):
    rng = np.random.default_rng(100 + d)
    x = rng.normal(size=(2000, d))
    direction = rng.normal(size=d)
    direction /= np.linalg.norm(direction)
    rho = 0.6
    y = rho * (x @ direction) + np.sqrt(1 - rho ** 2) * rng.normal(size=2000)
    true = -0.5 * np.log(1 - rho ** 2)
    assert abs(mi_ksg(x, y) - true) < (0.03 if d <= 3 else 0.09)


@pytest.mark.parametrize("d", [1, 3, 7])
def test_independent_variables_have_mi_near_zero(d):
    rng = np.random.default_rng(7 + d)
    assert abs(mi_ksg(rng.normal(size=(2000, d)), rng.normal(size=(2000, d)))) < 0.03


def test_constant_window_has_finite_very_low_entropy_and_mi_near_zero():
    frozen = np.full((30, 7), 0.37)
    h = entropy_kl(frozen)
    assert np.isfinite(h) and h < -100
    assert abs(mi_ksg(frozen, frozen)) < 0.2
    assert abs(mi_ksg(np.zeros(30), np.zeros(30))) < 0.2
    assert entropy_kl(frozen) == h  # the jitter is deterministic


def test_tie_rule_leaves_tie_free_data_unchanged():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(50, 3)), rng.normal(size=(50, 2))
    x[10] = x[11]  # a duplicate pair, but every k-th neighbour distance stays positive
    assert abs(entropy_kl(x) - reference_entropy(x, 5)) < 1e-9
    assert abs(mi_ksg(x, y) - reference_mi(x, y, 5)) < 1e-9


def test_partially_frozen_data_stays_finite():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(40, 2))
    x[20:] = x[20]
    assert np.isfinite(entropy_kl(x)) and np.isfinite(mi_ksg(x, rng.normal(size=(40, 2))))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_names_the_row(bad):
    x = np.zeros((20, 2))
    x[13, 1] = bad
    with pytest.raises(ValueError, match="x has a non-finite value .* in row 13"):
        entropy_kl(x)
    with pytest.raises(ValueError, match="y has a non-finite value .* in row 13"):
        mi_ksg(np.ones((20, 2)), x)


def test_bad_shapes_and_k():
    with pytest.raises(ValueError, match="zero-dimensional"):
        entropy_kl(np.zeros((10, 0)))
    with pytest.raises(ValueError, match=r"shape \(N,\) or \(N, d\)"):
        entropy_kl(np.float64(1.0))
    with pytest.raises(ValueError, match="same number of samples"):
        mi_ksg(np.zeros(10), np.zeros(11))
    with pytest.raises(ValueError, match="k=5 needs at least 6 samples"):
        entropy_kl(np.arange(5.0))
    with pytest.raises(ValueError, match="positive integer"):
        entropy_kl(np.arange(10.0), k=0)
