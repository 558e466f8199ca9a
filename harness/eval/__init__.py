"""Evaluation: one entry point, :func:`evaluate`, the same for every detector.

```python
cp = FunctionalCP(alpha).fit(detector.score(cal.successes()))   # the band rule; method="pointwise" for the paper's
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
    CalibrationCheck,
    PairedGap,
    PooledAUC,
    alarm_stats,
    auc_max_pooled,
    auc_per_step,
    balanced_accuracy_vs_progress,
    binary_auc,
    bootstrap_ci,
    calibration_check,
    first_scored_progress,
    first_scored_step,
    max_pooled,
    mean_std,
    paired_auc_gap,
    per_step_log_loss,
    pooled_auc,
    task_min_lengths,
    truncate_to_task_min_length,
    unscored_count,
)

__all__ = [
    "ALPHAS", "PROGRESS_POINTS", "AlarmStats", "CalibrationCheck", "EvalResult", "PairedGap", "PooledAUC",
    "alarm_stats",
    "alpha_table", "auc_max_pooled", "auc_per_step", "balanced_accuracy_vs_progress", "binary_auc", "bootstrap_ci",
    "calibration_check", "evaluate", "first_scored_progress", "first_scored_step", "max_pooled", "mean_std",
    "paired_auc_gap", "per_step_log_loss", "pooled_auc", "task_min_lengths", "truncate_to_task_min_length",
    "unscored_count",
]


@dataclass(frozen=True)
class EvalResult:
    """One detector on one test set with one threshold.

    ``auc`` is the max-pooled AUC (the leaderboard's), ``auc_per_step`` the
    AUC over all scored rollout-steps; ``unscored`` counts test rollouts the
    detector scored at no step; ``calibration`` checks the TNR on test successes against 1 − α.
    """

    auc: float
    auc_ci: tuple[float, float]
    auc_per_step: float
    ba_vs_progress: np.ndarray
    progress_points: tuple[float, ...]
    alarms: AlarmStats
    calibration: CalibrationCheck
    unscored: int
    alarm_progress: np.ndarray = field(repr=False)

    def as_dict(self) -> dict[str, object]:
        return {"auc": self.auc, "auc_ci": list(self.auc_ci), "auc_per_step": self.auc_per_step,
                "ba_vs_progress": dict(zip(map(str, self.progress_points), self.ba_vs_progress.tolist())),
                **self.alarms.as_dict(), "calibration": self.calibration.as_dict(), "unscored": self.unscored}


def evaluate(scores: Sequence[np.ndarray], labels: np.ndarray, cp: FunctionalCP, *,
             progress_points: Sequence[float] = PROGRESS_POINTS, n_boot: int = 1000, seed: int = 0) -> EvalResult:
    """AUC (with a bootstrap 95% CI over rollouts), BA versus progress, first-alarm statistics, calibration check.

    BA versus progress is NaN at progress points before the earliest normalised time at which the detector
    scored any test rollout: there it cannot speak, and a BA of 0.5 would be no measurement.
    """
    labels = np.asarray(labels)
    alarm_progress = cp.alarm_progress(scores)
    pooled = max_pooled(scores)
    ba = balanced_accuracy_vs_progress(alarm_progress, labels, progress_points)
    speaks = first_scored_progress(scores)
    ba = np.where(np.asarray(progress_points) >= speaks - 1e-12, ba, np.nan)  # the curve begins where it can speak
    ci = bootstrap_ci(lambda idx: binary_auc(labels[idx], pooled[idx]), len(labels), n_boot=n_boot,
                      seed=seed)
    return EvalResult(auc=auc_max_pooled(scores, labels), auc_ci=ci, auc_per_step=auc_per_step(scores, labels),
                      ba_vs_progress=ba, progress_points=tuple(progress_points),
                      alarms=alarm_stats(alarm_progress, labels),
                      calibration=calibration_check(alarm_progress, labels, cp.alpha), unscored=unscored_count(scores),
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
