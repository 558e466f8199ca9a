"""Reference values: the chunk scores (MMD, STAC-single, ACE) and the four action scores against direct formulas."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from harness.info import chunks, entropy_kl
from harness.info.actions import windowed_action_score
from plugins.detectors.fiper import trailing_mean


def _rbf_mmd_by_loops(x, y, gamma):
    def mean_kernel(a, b):
        return np.mean([math.exp(-gamma * float(np.sum((p - q) ** 2))) for p in a for q in b])

    return mean_kernel(x, x) + mean_kernel(y, y) - 2 * mean_kernel(x, y)


def test_mmd_matches_the_biased_v_statistic():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(7, 3)), rng.normal(loc=0.5, size=(9, 3))
    assert chunks.mmd_rbf(x, y, 0.3) == pytest.approx(_rbf_mmd_by_loops(x, y, 0.3), rel=1e-12)
    assert chunks.mmd_rbf(x, y, "inverse_dim") == pytest.approx(_rbf_mmd_by_loops(x, y, 1 / 3), rel=1e-12)
    pooled = np.vstack([x, y])
    squared = [float(np.sum((p - q) ** 2)) for p, q in itertools.product(pooled, pooled)]
    gamma = 1 / (2 * np.median([d for d in squared if d > 0]))
    assert chunks.mmd_rbf(x, y) == pytest.approx(_rbf_mmd_by_loops(x, y, gamma), rel=1e-12)
    assert chunks.mmd_rbf(x, x) == pytest.approx(0.0, abs=1e-12)


def test_stac_compares_the_overlap_of_consecutive_calls_without_the_gripper():
    rng = np.random.default_rng(1)
    calls = rng.normal(size=(4, 5, 6, 3))
    h = 2
    values = chunks.stac_mmd(calls, h, gamma=0.5, drop_dims=(-1,))
    assert values[0] == 0.0
    for c in range(1, 4):
        prev = calls[c - 1][:, h:, :2].reshape(5, -1)
        curr = calls[c][:, :4, :2].reshape(5, -1)
        assert values[c] == pytest.approx(_rbf_mmd_by_loops(prev, curr, 0.5), rel=1e-12)


def test_stac_single_is_the_mean_l2_gap_of_executed_chunks():
    rng = np.random.default_rng(2)
    calls = rng.normal(size=(3, 4, 5, 2))
    values = chunks.stac_single(calls, 2)
    expected = [0.0] + [np.mean([np.linalg.norm(calls[c - 1, 0, 2 + k] - calls[c, 0, k]) for k in range(3)])
                        for c in (1, 2)]
    np.testing.assert_allclose(values, expected, rtol=1e-12)


def test_ace_is_the_mean_per_position_entropy():
    rng = np.random.default_rng(3)
    samples = rng.normal(size=(16, 4, 2))
    expected = np.mean([entropy_kl(samples[:, position], 5) for position in range(4)])
    assert chunks.action_chunk_entropy(samples) == pytest.approx(expected, rel=1e-12)
    few = rng.normal(size=(4, 3, 2))
    gaussian = [0.5 * np.linalg.slogdet(2 * np.pi * np.e * (np.cov(few[:, p].T) + 1e-6 * np.eye(2)))[1]
                for p in range(3)]
    assert chunks.action_chunk_entropy(few) == pytest.approx(np.mean(gaussian), rel=1e-12)
    assert chunks.action_chunk_entropy(4 * samples) > chunks.action_chunk_entropy(samples)


def test_per_step_holds_or_places_call_values():
    np.testing.assert_array_equal(chunks.per_step(np.array([1.0, 2.0, 3.0]), 5, 2, hold=True), [1, 1, 2, 2, 3])
    np.testing.assert_array_equal(chunks.per_step(np.array([1.0, 2.0, 3.0]), 5, 2, hold=False), [1, 0, 2, 0, 3])


def test_trailing_mean():
    # NaN until the first full window: no opinion yet
    np.testing.assert_allclose(trailing_mean(np.array([1.0, 2.0, 3.0, 4.0]), 2), [np.nan, 1.5, 2.5, 3.5])


def _window(a, t, w):
    return a[max(0, t - w + 1):t + 1]


@pytest.mark.parametrize("name", ["var", "knn", "cos", "grad"])
def test_action_scores_match_the_papers_formulas(name):
    rng = np.random.default_rng(4)
    actions = rng.normal(size=(25, 3))
    actions[12] = 0.0  # a zero vector: cosine similarity 0 by convention
    w, k = 8, 3
    values = windowed_action_score(name, actions, window=w, k=k, warmup="grow")
    minimum = k + 1 if name == "knn" else 2
    assert np.isnan(values[:minimum - 1]).all() and np.isfinite(values[minimum - 1:]).all()
    full = windowed_action_score(name, actions, window=w, k=k)  # the default: from the first full window
    assert np.isnan(full[:w - 1]).all() and np.array_equal(full[w - 1:], values[w - 1:])
    for t in range(minimum - 1, len(actions)):
        a = _window(actions, t, w)
        n = len(a)
        if name == "var":
            expected = np.trace(np.atleast_2d(np.cov(a.T)))
        elif name == "knn":
            distances = [sorted(np.linalg.norm(a[i] - a[j]) for j in range(n) if j != i)[:k] for i in range(n)]
            expected = np.sum(distances) / (n * k)
        elif name == "cos":
            sims = []
            for i in range(n - 1):
                norm = np.linalg.norm(a[i]) * np.linalg.norm(a[i + 1])
                sims.append(a[i] @ a[i + 1] / norm if norm > 0 else 0.0)
            expected = 1 - np.mean(sims)
        else:
            expected = np.mean([np.abs(a[i + 1] - a[i]).sum() for i in range(n - 1)])
        assert values[t] == pytest.approx(expected, rel=1e-10), t
