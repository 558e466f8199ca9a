"""Z-normalisation of metric arrays with training statistics, and the pooled metric correlation matrix."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any, Self

import numpy as np

from harness.data import RolloutSet
from harness.errors import NotFittedError
from harness.info.metrics import METRICS


class MetricScaler:
    """z = (x − μ) / σ per metric, with μ and σ pooled over the valid (non-NaN) steps of training rollouts.

    Warm-up rows (NaN) become 0, the training mean, so downstream models see a
    neutral value until the window holds enough samples. A metric with zero
    training variance is divided by 1.
    """

    def fit(self, metric_arrays: Sequence[np.ndarray]) -> Self:
        pooled = np.vstack(metric_arrays)
        if not np.isfinite(pooled).any(axis=0).all():
            raise ValueError("some metric has no valid (non-NaN) training step; episodes may be shorter than "
                             "the warm-up (k + 2 steps)")
        self.mean_ = np.nanmean(pooled, axis=0)
        std = np.nanstd(pooled, axis=0)
        self.std_ = np.where(std > 0, std, 1.0)
        return self

    def transform(self, values: np.ndarray) -> np.ndarray:
        if not hasattr(self, "mean_"):
            raise NotFittedError("MetricScaler is not fitted yet: call fit(training metric arrays) first")
        return np.nan_to_num((np.asarray(values) - self.mean_) / self.std_, nan=0.0)

    def to_state(self) -> dict[str, Any]:
        return {"mean": self.mean_.tolist(), "std": self.std_.tolist()}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> MetricScaler:
        scaler = cls()
        scaler.mean_, scaler.std_ = np.array(state["mean"]), np.array(state["std"])
        return scaler


def metric_correlation(rollouts: RolloutSet | Sequence[np.ndarray], **signal_params: Any) -> np.ndarray:
    """Pooled Pearson correlation (m × m) of the metrics over all valid steps of all rollouts.

    Takes a RolloutSet (metrics computed with ``signal_params``, defaulting to
    all eight in :data:`METRICS` order, see :func:`rolloutset_metrics`) or
    precomputed metric arrays.
    """
    if isinstance(rollouts, RolloutSet):
        from harness.info.signals import rolloutset_metrics

        signal_params.setdefault("metrics", METRICS)
        arrays = rolloutset_metrics(rollouts, **signal_params)
    else:
        arrays = list(rollouts)
    pooled = np.vstack(arrays)
    pooled = pooled[np.isfinite(pooled).all(axis=1)]
    if len(pooled) < 2:
        raise ValueError("metric_correlation needs at least two valid steps")
    return np.corrcoef(pooled, rowvar=False)


def per_policy_normalised_metrics(rollouts: RolloutSet, *, projection: str = "vae", seed: int = 0,
                                  progress: Callable[[Iterable[str]], Iterable[str]] = iter,
                                  **projection_params: Any) -> tuple[list[np.ndarray], np.ndarray]:
    """All eight metrics, z-scored per policy, and the failure labels, grouped by policy (sorted).

    Each policy gets its own projection (``projection`` with ``projection_params``) and scaler, fitted on
    its own rollouts: the label-free view used for the correlation heatmap and the signal traces.
    ``progress`` wraps the iteration over policies (a progress bar).
    """
    from harness.info.projection import make_projection
    from harness.info.signals import rolloutset_metrics

    signals: list[np.ndarray] = []
    labels: list[int] = []
    for policy in progress(sorted({info.policy for info in rollouts.infos})):
        source = rollouts.filter(policy=policy).load()
        fitted = make_projection(projection, **projection_params).fit(source, seed=seed)
        values = rolloutset_metrics(source, projection=fitted, metrics=METRICS)
        scaler = MetricScaler().fit(values)
        signals.extend(scaler.transform(v) for v in values)
        labels.extend(source.labels())
    return signals, np.asarray(labels)
