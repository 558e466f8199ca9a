"""The memoryless baseline: logistic regression on per-step signals, and the exhaustive subset search.

Each step is scored on its own (no temporal model): scikit-learn's
LogisticRegression (lbfgs, C = 1.0) on the step's signals scaled with
global training statistics, every step labelled with its trajectory's outcome.
Unscored steps (a NaN feature) are left out of the fit and score NaN.
The subset search fits one model per non-empty subset of the eight metrics
(255) and ranks them by pooled per-step AUC on held-out rollouts, reproducing
the layout of the paper's table "feature_results".
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score


def fit_step_logreg(features: Sequence[np.ndarray], labels: np.ndarray) -> LogisticRegression:
    """LogisticRegression(lbfgs, C=1) on the scored steps of per-step (T, m) features, each with its rollout's label."""
    x = np.vstack(features)
    y = np.concatenate([np.full(len(f), label) for f, label in zip(features, labels)])
    scored = np.isfinite(x).all(axis=1)
    x, y = x[scored], y[scored]
    if len(np.unique(y)) < 2:
        raise ValueError("logistic regression needs scored training steps of both outcomes")
    return LogisticRegression(solver="lbfgs", C=1.0, max_iter=1000).fit(x, y)


def predict_steps(model: LogisticRegression, features: np.ndarray) -> np.ndarray:
    """P(failure) of each step of one rollout's (T, m) features; NaN where a feature is unscored."""
    scored = np.isfinite(features).all(axis=1)
    out = np.full(len(features), np.nan)
    if scored.any():
        out[scored] = model.predict_proba(features[scored])[:, 1]
    return out


@dataclass(frozen=True)
class SubsetResult:
    signals: tuple[str, ...]
    auc: float

    @property
    def size(self) -> int:
        return len(self.signals)


def subset_search(names: Sequence[str], train: Sequence[np.ndarray], train_labels: np.ndarray,
                  test: Sequence[np.ndarray], test_labels: np.ndarray) -> list[SubsetResult]:
    """Every non-empty subset of the signal columns, ranked by pooled per-step test AUC (best first)."""
    y_test = np.concatenate([np.full(len(f), label) for f, label in zip(test, test_labels)])
    results = []
    for size in range(1, len(names) + 1):
        for columns in itertools.combinations(range(len(names)), size):
            model = fit_step_logreg([f[:, columns] for f in train], train_labels)
            scores = model.predict_proba(np.vstack([f[:, columns] for f in test]))[:, 1]
            results.append(SubsetResult(tuple(names[c] for c in columns), float(roc_auc_score(y_test, scores))))
    return sorted(results, key=lambda r: (-r.auc, r.size, r.signals))


def feature_results_table(results: Sequence[SubsetResult], top: int = 4) -> list[tuple[int, int, str, float]]:
    """Rows (size, rank, subset, AUC): the ``top`` subsets of each size, as in the paper's table."""
    rows = []
    for size in sorted({r.size for r in results}):
        best = [r for r in results if r.size == size][:top]
        rows.extend((size, rank + 1, " + ".join(r.signals), r.auc) for rank, r in enumerate(best))
    return rows
