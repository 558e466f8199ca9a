"""Evaluation metrics shared by every detector and leaderboard.

Conventions: failure is the positive class (label 1); a rollout's first alarm
is the first step whose score is strictly above the threshold θ(t); times are
normalised, step t of T at t / (T − 1).

* AUC of the max-pooled score, P_max = max_t s_t (scikit-learn's ROC AUC).
* Balanced accuracy versus progress: at progress p, a rollout counts as
  flagged if it alarmed at a normalised time ≤ p; BA = (TPR + TNR) / 2.
* At the first alarm: TPR, TNR, BA, and the mean detection time over true
  failures, with undetected failures counting as 1.0.
* Length leakage: when an environment ends successful episodes early, episode
  length gives the label away. :func:`truncate_to_task_min_length` cuts every
  rollout of a task to the task's shortest rollout (SAFE's ``task_min_step``).
  Apply it to both the calibration and the test score curves before fitting
  the threshold and evaluating; :func:`harness.eval.evaluate` takes the curves
  as given.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.metrics import roc_auc_score

PROGRESS_POINTS = tuple(np.round(np.arange(1, 11) / 10, 1))
ALPHAS = (0.05, 0.10, 0.15, 0.20)


def auc_max_pooled(scores: Sequence[np.ndarray], labels: np.ndarray) -> float:
    """ROC AUC of each rollout's maximum score; NaN when only one class is present."""
    labels = np.asarray(labels)
    if len(np.unique(labels)) < 2:
        return float("nan")
    return float(roc_auc_score(labels, [np.max(s) for s in scores]))


def _rates(flagged: np.ndarray, labels: np.ndarray) -> tuple[float, float]:
    positives, negatives = labels == 1, labels == 0
    tpr = float(flagged[positives].mean()) if positives.any() else 0.0
    tnr = float((~flagged[negatives]).mean()) if negatives.any() else 0.0
    return tpr, tnr


def balanced_accuracy_vs_progress(alarm_progress: np.ndarray, labels: np.ndarray,
                                  points: Sequence[float] = PROGRESS_POINTS) -> np.ndarray:
    """BA at each progress point; ``alarm_progress`` is NaN for rollouts that never alarm."""
    alarm_progress = np.asarray(alarm_progress, dtype=np.float64)
    labels = np.asarray(labels)
    out = []
    for point in points:
        flagged = np.nan_to_num(alarm_progress, nan=np.inf) <= point + 1e-12
        tpr, tnr = _rates(flagged, labels)
        out.append((tpr + tnr) / 2)
    return np.array(out)


@dataclass(frozen=True)
class AlarmStats:
    """Classification at the first alarm, and how early true failures are caught."""

    tpr: float
    tnr: float
    balanced_accuracy: float
    detection_time: float

    def as_dict(self) -> dict[str, float]:
        return {"tpr": self.tpr, "tnr": self.tnr, "balanced_accuracy": self.balanced_accuracy,
                "detection_time": self.detection_time}


def alarm_stats(alarm_progress: np.ndarray, labels: np.ndarray) -> AlarmStats:
    """TPR, TNR and BA with "alarmed at all" as the prediction; mean normalised detection time of failures."""
    alarm_progress = np.asarray(alarm_progress, dtype=np.float64)
    labels = np.asarray(labels)
    tpr, tnr = _rates(~np.isnan(alarm_progress), labels)
    failures = alarm_progress[labels == 1]
    detection = float(np.nan_to_num(failures, nan=1.0).mean()) if len(failures) else float("nan")
    return AlarmStats(tpr, tnr, (tpr + tnr) / 2, detection)


def bootstrap_ci(statistic: Callable[[np.ndarray], float], n_items: int, *, n_boot: int = 1000, seed: int = 0,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile confidence interval of ``statistic(indices)`` over rollouts resampled with replacement.

    Resamples where the statistic is undefined (NaN, e.g. one class only) are skipped.
    """
    rng = np.random.default_rng(seed)
    values = [statistic(rng.integers(0, n_items, n_items)) for _ in range(n_boot)]
    values = np.array([v for v in values if np.isfinite(v)])
    if len(values) == 0:
        return float("nan"), float("nan")
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard deviation (ddof=0) over seeds, ignoring NaN."""
    values = np.asarray(values, dtype=np.float64)
    return float(np.nanmean(values)), float(np.nanstd(values))


def task_min_lengths(lengths: Sequence[int], tasks: Sequence[str]) -> dict[str, int]:
    """Shortest rollout length of each task."""
    out: dict[str, int] = {}
    for length, task in zip(lengths, tasks):
        out[task] = min(out.get(task, length), int(length))
    return out


def truncate_to_task_min_length(scores: Sequence[np.ndarray], tasks: Sequence[str],
                                min_lengths: dict[str, int]) -> list[np.ndarray]:
    """Each score curve cut to its task's shortest length (see the module notes on length leakage)."""
    return [np.asarray(s)[:min_lengths[task]] for s, task in zip(scores, tasks)]
