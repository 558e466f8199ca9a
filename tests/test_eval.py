"""Evaluation metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from harness.detect.conformal import FunctionalCP
from harness.eval import (
    alarm_stats,
    alpha_table,
    auc_max_pooled,
    balanced_accuracy_vs_progress,
    bootstrap_ci,
    evaluate,
    mean_std,
    task_min_lengths,
    truncate_to_task_min_length,
)


def test_auc_uses_the_maximum_of_each_curve():
    scores = [np.array([0.1, 0.9, 0.1]), np.array([0.5, 0.5]), np.array([0.2, 0.3])]
    assert auc_max_pooled(scores, np.array([1, 0, 0])) == 1.0
    assert auc_max_pooled(scores, np.array([0, 1, 0])) == 0.5
    assert np.isnan(auc_max_pooled(scores, np.array([1, 1, 1])))


def test_balanced_accuracy_versus_progress():
    alarm = np.array([0.15, 0.55, np.nan, 0.35])  # failure, failure, success, success
    labels = np.array([1, 1, 0, 0])
    ba = balanced_accuracy_vs_progress(alarm, labels, points=(0.1, 0.2, 0.4, 0.6))
    np.testing.assert_allclose(ba, [0.5, 0.75, 0.5, 0.75])


def test_alarm_stats_count_undetected_failures_as_one():
    stats = alarm_stats(np.array([0.2, np.nan, 0.4, np.nan]), np.array([1, 1, 0, 0]))
    assert (stats.tpr, stats.tnr, stats.balanced_accuracy) == (0.5, 0.5, 0.5)
    assert stats.detection_time == pytest.approx(0.6)


def test_bootstrap_ci_brackets_the_statistic_and_is_seeded():
    values = np.random.default_rng(0).normal(size=200)
    low, high = bootstrap_ci(lambda idx: float(values[idx].mean()), len(values), seed=1)
    assert low < values.mean() < high and high - low < 0.4
    assert bootstrap_ci(lambda idx: float(values[idx].mean()), len(values), seed=1) == (low, high)
    assert mean_std([1.0, 3.0, np.nan]) == (2.0, 1.0)


def test_each_bootstrap_auc_is_the_rank_sum_auc_of_its_resample_exactly():
    """The bootstrap counts each resample's draws instead of ranking it; every resample's AUC must still be the
    Mann–Whitney rank-sum AUC of the rollouts it drew (ties half, to the last bit), and NaN where it drew a
    NaN score."""
    from scipy.stats import rankdata

    from harness.eval.metrics import Draws, _auc_of_draws, _draw_counts

    rng = np.random.default_rng(3)
    for n, tied, unscored in ((6, True, False), (57, True, True), (120, False, True)):
        labels = rng.integers(0, 2, n)
        labels[:2] = [0, 1]
        scores = rng.integers(0, 4, n).astype(float) if tied else rng.normal(size=n)
        if unscored:
            scores[rng.integers(0, n)] = np.nan
        negatives, positives = np.flatnonzero(labels == 0), np.flatnonzero(labels == 1)
        drawn_negatives = rng.choice(len(negatives), (200, len(negatives)))
        drawn_positives = rng.choice(len(positives), (200, len(positives)))
        draws = Draws(negatives, positives, _draw_counts(drawn_negatives, len(negatives)),
                      _draw_counts(drawn_positives, len(positives)))
        ranks = rankdata(np.hstack([scores[negatives][drawn_negatives], scores[positives][drawn_positives]]), axis=1)
        p, q = len(positives), len(negatives)
        expected = (ranks[:, q:].sum(axis=1) - p * (p + 1) / 2) / (p * q)
        np.testing.assert_array_equal(_auc_of_draws(scores, draws), expected)
        assert np.isnan(expected).any() == unscored


def test_length_leakage_truncation():
    lengths = task_min_lengths([50, 30, 80], ["a", "a", "b"])
    assert lengths == {"a": 30, "b": 80}
    cut = truncate_to_task_min_length([np.arange(50), np.arange(30), np.arange(80)], ["a", "a", "b"], lengths)
    assert [len(c) for c in cut] == [30, 30, 80]


def test_evaluate_and_alpha_table_on_separable_scores():
    rng = np.random.default_rng(0)
    smooth = lambda: rng.normal() + rng.normal(scale=0.01, size=60)  # noqa: E731
    calibration = [smooth() for _ in range(40)]
    successes = [smooth() for _ in range(20)]
    failures = [smooth() + np.r_[np.zeros(30), np.full(30, 8.0)] for _ in range(20)]
    scores, labels = successes + failures, np.array([0] * 20 + [1] * 20)
    result = evaluate(scores, labels, FunctionalCP(alpha=0.1).fit(calibration), n_boot=200)
    assert result.auc > 0.95 and result.auc_ci[0] <= result.auc <= result.auc_ci[1] + 1e-12
    assert result.alarms.tpr == 1.0 and result.alarms.tnr >= 0.7 and 0.4 < result.alarms.detection_time < 0.6
    assert result.ba_vs_progress[0] <= result.ba_vs_progress[-1]
    rows = alpha_table(scores, labels, calibration)
    assert [(r["method"], r["alpha"]) for r in rows[:2]] == [("pointwise", 0.05), ("pointwise", 0.10)]
    assert len(rows) == 8 and all(0 <= r["tnr"] <= 1 for r in rows)


def test_binary_auc_is_scikit_learns_roc_auc_with_ties():
    from sklearn.metrics import roc_auc_score

    from harness.eval import binary_auc

    rng = np.random.default_rng(0)
    for n in (5, 40, 300):
        labels = rng.integers(0, 2, n)
        labels[:2] = [0, 1]
        scores = np.round(rng.normal(size=n), 1)  # rounded: many ties
        assert binary_auc(labels, scores) == pytest.approx(roc_auc_score(labels, scores), abs=1e-12)
    assert np.isnan(binary_auc(np.ones(4), np.arange(4.0)))
    with pytest.raises(ValueError, match="finite scores"):
        binary_auc(np.array([0, 1]), np.array([0.1, np.nan]))
