"""Evaluation metrics shared by every detector and leaderboard.

Conventions: failure is the positive class (label 1); a rollout's first alarm
is the first step whose score is strictly above the threshold θ(t); times are
normalised, step t of T at t / (T − 1).

* NaN scores mean "no opinion yet" (e.g. before a detector's first full
  window): they never alarm and never enter pooling. A rollout with no
  scored step at all pools below every scored one (it never alarms, so it is
  predicted a success); :func:`unscored_count` says how many there were.
* AUC of the max-pooled score, P_max = max_t s_t over scored steps (scikit-learn's ROC AUC).
* Per-step AUC: every scored step of every rollout is one sample labelled
  with its rollout's outcome (the paper's metric for memoryless models).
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
from typing import Any, NamedTuple

import numpy as np

PROGRESS_POINTS = tuple(np.round(np.arange(1, 11) / 10, 1))
ALPHAS = (0.05, 0.10, 0.15, 0.20)


def max_pooled(scores: Sequence[np.ndarray]) -> np.ndarray:
    """Each rollout's largest scored value; rollouts with no scored step get a value below every scored one."""
    pooled = np.array([np.nanmax(s) if np.isfinite(s).any() else np.nan for s in map(np.asarray, scores)])
    finite = pooled[np.isfinite(pooled)]
    floor = (finite.min() - 1.0) if len(finite) else 0.0
    return np.where(np.isfinite(pooled), pooled, floor)


def unscored_count(scores: Sequence[np.ndarray]) -> int:
    """How many rollouts have no scored (finite) step."""
    return sum(not np.isfinite(np.asarray(s)).any() for s in scores)


def first_scored_step(scores: Sequence[np.ndarray]) -> int | None:
    """The earliest step at which the detector scored any of these rollouts (None if it scored none)."""
    firsts = [int(np.flatnonzero(np.isfinite(s))[0]) for s in map(np.asarray, scores) if np.isfinite(s).any()]
    return min(firsts) if firsts else None


def first_scored_progress(scores: Sequence[np.ndarray]) -> float:
    """The earliest normalised time (t / (T − 1)) of a scored step over these rollouts; 1.0 if none is scored."""
    times = [np.flatnonzero(np.isfinite(s))[0] / max(len(s) - 1, 1) for s in map(np.asarray, scores)
             if np.isfinite(s).any()]
    return float(min(times)) if times else 1.0


def binary_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """ROC AUC of finite ``scores`` for labels 1 (failure) and 0: the Mann–Whitney statistic with ties counted
    one half, equal to scikit-learn's ``roc_auc_score`` at a small fraction of its cost (a cell's bootstrap
    computes it thousands of times); NaN when only one class is present."""
    labels, scores = np.asarray(labels) == 1, np.asarray(scores, dtype=np.float64)
    if not np.isfinite(scores).all():
        raise ValueError("binary_auc needs finite scores; pool or drop unscored steps first")
    positives = int(labels.sum())
    negatives = len(labels) - positives
    if positives == 0 or negatives == 0:
        return float("nan")
    _, tied, counts = np.unique(scores, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2.0)[tied]  # the average rank of each group of equal scores
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


def auc_max_pooled(scores: Sequence[np.ndarray], labels: np.ndarray) -> float:
    """ROC AUC of each rollout's maximum scored value; NaN when only one class is present."""
    return binary_auc(labels, max_pooled(scores))


def auc_per_step(scores: Sequence[np.ndarray], labels: np.ndarray) -> float:
    """ROC AUC over all scored rollout-steps, each labelled with its rollout's outcome; NaN with one class."""
    values = [np.asarray(s, dtype=np.float64) for s in scores]
    y = np.concatenate([np.full(np.isfinite(v).sum(), label) for v, label in zip(values, np.asarray(labels))])
    x = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.empty(0)
    return binary_auc(y, x)


def per_step_log_loss(probabilities: Sequence[np.ndarray], labels: np.ndarray) -> float:
    """Mean binary log loss of per-step P(failure) over all scored rollout-steps, each labelled with its
    rollout's outcome (the GRUs' per-step target); probabilities are clipped to [1e-12, 1 − 1e-12]."""
    values = [np.asarray(p, dtype=np.float64) for p in probabilities]
    y = np.concatenate([np.full(np.isfinite(v).sum(), label, dtype=np.float64)
                        for v, label in zip(values, np.asarray(labels))])
    p = np.clip(np.concatenate([v[np.isfinite(v)] for v in values]), 1e-12, 1 - 1e-12)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


@dataclass(frozen=True)
class CalibrationCheck:
    """Empirical true-negative rate on test successes against the 1 − α the threshold promises.

    ``low``/``high``: the Clopper–Pearson 95% interval of the TNR; ``short`` is
    True when even the interval's top lies below 1 − α (the rule alarms on
    successes more often than α allows, beyond sampling noise).
    """

    alpha: float
    successes: int
    tnr: float
    low: float
    high: float

    @property
    def short(self) -> bool:
        return bool(self.successes > 0 and self.high < 1 - self.alpha)

    def as_dict(self) -> dict[str, float | int | bool]:
        return {"alpha": self.alpha, "successes": self.successes, "tnr": self.tnr, "tnr_low": self.low,
                "tnr_high": self.high, "short": self.short}


def calibration_check(alarm_progress: np.ndarray, labels: np.ndarray, alpha: float,
                      level: float = 0.95) -> CalibrationCheck:
    """TNR over the test successes (no alarm anywhere) with its exact binomial interval."""
    quiet = np.isnan(np.asarray(alarm_progress, dtype=np.float64)[np.asarray(labels) == 0])
    n, k = len(quiet), int(quiet.sum())
    low, high = binomial_interval(k, n, level)
    return CalibrationCheck(alpha, n, k / n if n else float("nan"), low, high)


def binomial_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper–Pearson) ``level`` interval of a rate of ``k`` in ``n``; NaN for ``n = 0``."""
    from scipy.stats import beta

    if n == 0:
        return float("nan"), float("nan")
    tail = (1 - level) / 2
    low = float(beta.ppf(tail, k, n - k + 1)) if k > 0 else 0.0
    high = float(beta.ppf(1 - tail, k + 1, n - k)) if k < n else 1.0
    return low, high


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


@dataclass(frozen=True)
class PairedGap:
    """The mean over groups (seeds) of AUC(first) − AUC(second) on the same rollouts, with its paired interval.

    ``verdict`` reads the interval: ``"below"`` when it lies wholly below 0 (the first is worse, beyond noise),
    ``"above"`` when wholly above, ``"indistinguishable"`` when it contains 0.
    """

    gap: float
    low: float
    high: float
    rollouts: int

    @property
    def verdict(self) -> str:
        if not (np.isfinite(self.low) and np.isfinite(self.high)):
            return "undefined"
        return "below" if self.high < 0 else "above" if self.low > 0 else "indistinguishable"


def paired_auc_gap(groups: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], *, n_boot: int = 2000,
                   seed: int = 0, level: float = 0.95) -> PairedGap:
    """AUC difference of two detectors scored on the same rollouts, with a paired, stratified bootstrap interval.

    ``groups``: one ``(first, second, labels)`` per seed, the two detectors' pooled per-rollout scores and the
    rollouts' labels, aligned. Each resample draws every group's successes and failures with replacement (so both
    classes stay present) and scores both detectors on the same draw, so the interval is that of the difference,
    not of two independent AUCs; the statistic is the mean over groups. Two detectors on ~30 test rollouts differ
    by ±0.1 in AUC by chance alone, which is why a floor is judged by this interval, not by the point gap.
    """
    point, low, high, rollouts = _mean_over_groups(
        [((_floats(first), _floats(second)), labels) for first, second, labels in groups],
        lambda scores, draws: _auc_of_draws(scores[0], draws) - _auc_of_draws(scores[1], draws), n_boot, seed, level)
    return PairedGap(point, low, high, rollouts)


@dataclass(frozen=True)
class PooledAUC:
    """The mean AUC over groups (the seeds of a protocol, or every cell of a protocol kind) with its stratified
    bootstrap ``level`` interval, over ``rollouts`` test rollouts in ``groups`` groups."""

    auc: float
    low: float
    high: float
    rollouts: int
    groups: int


def pooled_auc(groups: Sequence[tuple[np.ndarray, np.ndarray]], *, n_boot: int = 2000, seed: int = 0,
               level: float = 0.95) -> PooledAUC:
    """The mean over ``groups`` (one ``(scores, labels)`` per cell: pooled per-rollout scores and labels) of the
    AUC, with a stratified bootstrap interval: each resample draws every group's successes and failures with
    replacement and takes the mean of the groups' AUCs. Groups with one class only are left out."""
    usable = [(_floats(scores), labels) for scores, labels in groups if len(np.unique(labels)) == 2]
    point, low, high, rollouts = _mean_over_groups(usable, _auc_of_draws, n_boot, seed, level)
    return PooledAUC(point, low, high, rollouts, len(usable))


def _mean_over_groups(groups: Sequence[tuple[Any, np.ndarray]],
                      statistic: Callable[[Any, Draws], np.ndarray], n_boot: int, seed: int,
                      level: float) -> tuple[float, float, float, int]:
    """``statistic(scores, draws)`` of every group on its rollouts and on ``n_boot`` stratified resamples of
    them (:class:`Draws`); the mean over groups, its percentile interval and the number of rollouts. Groups
    with one class only are skipped."""
    rng = np.random.default_rng(seed)
    point, resampled, rollouts = [], [], 0
    for scores, labels in groups:
        labels = np.asarray(labels, dtype=np.float64)
        negatives, positives = np.flatnonzero(labels == 0), np.flatnonzero(labels == 1)
        if len(negatives) == 0 or len(positives) == 0:
            continue
        rollouts += len(labels)
        point.append(statistic(scores, Draws(negatives, positives, np.ones((1, len(negatives))),
                                             np.ones((1, len(positives)))))[0])
        # Positions within each class, drawn as rng.choice(class indices, ...) draws them.
        drawn_negatives = rng.choice(len(negatives), (n_boot, len(negatives)))
        drawn_positives = rng.choice(len(positives), (n_boot, len(positives)))
        resampled.append(statistic(scores, Draws(negatives, positives, _draw_counts(drawn_negatives, len(negatives)),
                                                 _draw_counts(drawn_positives, len(positives)))))
    if not point:
        return float("nan"), float("nan"), float("nan"), 0
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(np.mean(resampled, axis=0), [tail, 100 - tail])
    return float(np.mean(point)), float(low), float(high), rollouts


class Draws(NamedTuple):
    """Resamples of one group's rollouts, as counts: row b draws success ``negatives[q]``
    ``negative_counts[b, q]`` times and failure ``positives[p]`` ``positive_counts[b, p]`` times."""

    negatives: np.ndarray
    positives: np.ndarray
    negative_counts: np.ndarray
    positive_counts: np.ndarray


def _floats(values: Sequence[float] | np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _auc_of_draws(scores: np.ndarray, draws: Draws) -> np.ndarray:
    """ROC AUC of each resample (Mann–Whitney, ties counted half), NaN for one that draws a NaN score.

    A resample only repeats rollouts, so its statistic is ``Σ_pq b_p · W_pq · a_q / (P·N)``, with ``b`` and
    ``a`` how often it draws each failure and each success and ``W_pq`` = 1, ½ or 0 as failure p scores
    above, level with or below success q: one matrix product over every resample instead of ranking each.
    The sums are of halves and integers, exact in float64, so each AUC is the rank-sum formula's to the bit.
    """
    failures, successes = scores[draws.positives], scores[draws.negatives]
    above = failures[:, None] - successes[None, :]
    wins = (above > 0) + 0.5 * (above == 0)
    auc = ((draws.positive_counts @ wins) * draws.negative_counts).sum(axis=1) / (
        len(draws.positives) * len(draws.negatives))
    unscored_failures, unscored_successes = np.isnan(failures), np.isnan(successes)
    if unscored_failures.any() or unscored_successes.any():
        auc[(draws.positive_counts[:, unscored_failures].any(axis=1)
             | draws.negative_counts[:, unscored_successes].any(axis=1))] = np.nan
    return auc


def _draw_counts(rows: np.ndarray, n_items: int) -> np.ndarray:
    """How often each row of indices into ``n_items`` items draws each item: (rows, n_items), float64."""
    offsets = (np.arange(len(rows)) * n_items)[:, None]
    return np.bincount((rows + offsets).ravel(), minlength=len(rows) * n_items).reshape(len(rows), n_items).astype(
        np.float64)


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
