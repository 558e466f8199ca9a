"""Evaluation: one entry point, :func:`evaluate`, the same for every detector.

```python
cp = FunctionalCP(alpha).fit(detector.score(cal.successes()))
result = harness.eval.evaluate(detector.score(test), test.labels(), cp)
```

For the α table over both conformal variants, :func:`alpha_table` fits the
thresholds itself from calibration success scores.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from harness.detect.conformal import METHODS, FunctionalCP
from harness.eval.metrics import (
    ALPHAS,
    PROGRESS_POINTS,
    AlarmStats,
    alarm_stats,
    auc_max_pooled,
    balanced_accuracy_vs_progress,
    bootstrap_ci,
    mean_std,
    task_min_lengths,
    truncate_to_task_min_length,
)

__all__ = [
    "ALPHAS", "PROGRESS_POINTS", "AlarmStats", "EvalResult", "alarm_stats", "alpha_table", "auc_max_pooled",
    "balanced_accuracy_vs_progress", "bootstrap_ci", "evaluate", "mean_std", "task_min_lengths",
    "truncate_to_task_min_length",
]


@dataclass(frozen=True)
class EvalResult:
    """One detector on one test set with one threshold."""

    auc: float
    auc_ci: tuple[float, float]
    ba_vs_progress: np.ndarray
    progress_points: tuple[float, ...]
    alarms: AlarmStats
    alarm_progress: np.ndarray = field(repr=False)

    def as_dict(self) -> dict[str, object]:
        return {"auc": self.auc, "auc_ci": list(self.auc_ci),
                "ba_vs_progress": dict(zip(map(str, self.progress_points), self.ba_vs_progress.tolist())),
                **self.alarms.as_dict()}


def evaluate(scores: Sequence[np.ndarray], labels: np.ndarray, cp: FunctionalCP, *,
             progress_points: Sequence[float] = PROGRESS_POINTS, n_boot: int = 1000, seed: int = 0) -> EvalResult:
    """AUC (with a bootstrap 95% CI over rollouts), BA versus progress and first-alarm statistics."""
    labels = np.asarray(labels)
    alarm_progress = cp.alarm_progress(scores)
    pooled = np.array([np.max(s) for s in scores])
    ci = bootstrap_ci(lambda idx: auc_max_pooled(pooled[idx, None], labels[idx]), len(labels), n_boot=n_boot,
                      seed=seed)
    return EvalResult(auc=auc_max_pooled(scores, labels), auc_ci=ci,
                      ba_vs_progress=balanced_accuracy_vs_progress(alarm_progress, labels, progress_points),
                      progress_points=tuple(progress_points), alarms=alarm_stats(alarm_progress, labels),
                      alarm_progress=alarm_progress)


def alpha_table(scores: Sequence[np.ndarray], labels: np.ndarray, calibration_success_scores: Sequence[np.ndarray],
                *, alphas: Sequence[float] = ALPHAS, methods: Sequence[str] = METHODS,
                seed: int = 0) -> list[dict[str, float | str]]:
    """First-alarm TPR, TNR, BA and detection time for each conformal variant and α."""
    rows: list[dict[str, float | str]] = []
    for method in methods:
        for alpha in alphas:
            cp = FunctionalCP(alpha=alpha, method=method, seed=seed).fit(calibration_success_scores)
            stats = alarm_stats(cp.alarm_progress(scores), np.asarray(labels))
            rows.append({"method": method, "alpha": alpha, **stats.as_dict()})
    return rows
