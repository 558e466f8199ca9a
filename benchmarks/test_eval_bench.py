"""Speed of a cell's evaluation: the AUC its bootstrap computes a thousand times per α and rule.

* ``auc``: one AUC of 60 pooled test scores (a v1 protocol's test set) with ``harness.eval.binary_auc``
  against scikit-learn's ``roc_auc_score`` (the reference it replaced; the two agree to 1e-12, tested in
  ``tests/test_eval.py``).
* ``evaluate``: ``harness.eval.evaluate`` of 60 test rollouts of 50 steps (1,000 bootstrap resamples).
"""

from __future__ import annotations

import numpy as np
import pytest

from harness.detect.conformal import FunctionalCP
from harness.eval import binary_auc, evaluate

RNG = np.random.default_rng(0)
LABELS = np.r_[np.zeros(30, int), np.ones(30, int)]
POOLED = RNG.normal(size=60) + 0.5 * LABELS


@pytest.mark.benchmark(group="auc")
def test_binary_auc(benchmark):
    assert 0.5 < benchmark(binary_auc, LABELS, POOLED) < 1


@pytest.mark.benchmark(group="auc")
def test_scikit_learn_roc_auc_reference(benchmark):
    from sklearn.metrics import roc_auc_score

    assert benchmark(roc_auc_score, LABELS, POOLED) == pytest.approx(binary_auc(LABELS, POOLED), abs=1e-12)


@pytest.mark.benchmark(group="evaluate")
def test_evaluate_one_cell(benchmark):
    curves = [np.cumsum(RNG.normal(size=50)) / 10 + 0.02 * label * np.arange(50) for label in LABELS]
    cp = FunctionalCP(0.2).fit([curve for curve, label in zip(curves, LABELS) if label == 0])
    result = benchmark.pedantic(evaluate, args=(curves, LABELS, cp), rounds=3, iterations=1)
    assert 0.5 < result.auc <= 1
