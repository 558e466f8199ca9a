"""Scaling of metric arrays with training statistics, and the pooled metric correlation matrix."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any, Self

import numpy as np

from harness.data import RolloutSet
from harness.errors import NotFittedError
from harness.info.metrics import METRICS


SCALINGS = ("robust", "standard")


class MetricScaler:
    """Per-metric scaling with statistics pooled over the scored (non-NaN) steps of training rollouts.

    * ``"robust"`` (default): z = (x − median) / IQR. A frozen window repeats
      one embedding, and the tie jitter of 1e-10·max|x| then gives
      H ≈ d·log(1e-10): a handful of such steps would set a mean and a
      standard deviation for every other step, while the median and the
      inter-quartile range do not move.
    * ``"standard"``: z = (x − mean) / std, the paper's z-normalisation.

    ``clip`` (default 5) bounds |z|, so the same outliers reach the GRU as
    "very low" rather than as values 50 scale units out; ``None`` keeps them.
    ``transform(values, clipped=False)`` gives the unclipped values, for
    consumers that compare magnitudes (the mode diagnosis: a clip caps every
    failure's deviation at one value, whatever its mode).
    A metric with zero training spread is divided by 1. Unscored steps stay
    NaN: what a consumer does with them is the consumer's rule (the GRU
    pipeline masks them, see :mod:`harness.detect.gru`).
    """

    def __init__(self, scaling: str = "robust", clip: float | None = 5.0) -> None:
        if scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {SCALINGS}, got {scaling!r}")
        if clip is not None and not clip > 0:
            raise ValueError(f"clip must be positive or None, got {clip!r}")
        self.scaling = scaling
        self.clip = clip

    def fit(self, metric_arrays: Sequence[np.ndarray]) -> Self:
        pooled = np.vstack(metric_arrays)
        if not np.isfinite(pooled).any(axis=0).all():
            raise ValueError("some metric has no scored (non-NaN) training step; episodes may be shorter than "
                             "the first full window")
        if self.scaling == "robust":
            low, self.center_, high = np.nanpercentile(pooled, [25, 50, 75], axis=0)
            spread = high - low
        else:
            self.center_, spread = np.nanmean(pooled, axis=0), np.nanstd(pooled, axis=0)
        self.scale_ = np.where(spread > 0, spread, 1.0)
        return self

    def transform(self, values: np.ndarray, *, clipped: bool = True) -> np.ndarray:
        """Scaled values (clipped to ±``clip`` unless ``clipped=False``), NaN where the input is NaN."""
        scaled, bounded = self.scaled_and_clipped(values)
        return bounded if clipped else scaled

    def scaled_and_clipped(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both forms of :meth:`transform` from one scaling: unclipped (what the mode diagnosis reads) and
        clipped (what the GRUs read), as an online monitor needs at every step."""
        if not hasattr(self, "center_"):
            raise NotFittedError("MetricScaler is not fitted yet: call fit(training metric arrays) first")
        scaled = (np.asarray(values, dtype=np.float64) - self.center_) / self.scale_
        if self.clip is None:
            return scaled, scaled
        return scaled, np.minimum(np.maximum(scaled, -self.clip), self.clip)  # np.clip's values, NaN kept

    def to_state(self) -> dict[str, Any]:
        return {"scaling": self.scaling, "clip": self.clip, "center": self.center_.tolist(),
                "scale": self.scale_.tolist()}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> MetricScaler:
        scaler = cls(state["scaling"], state["clip"])
        scaler.center_, scaler.scale_ = np.array(state["center"]), np.array(state["scale"])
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
    """All eight metrics, scaled per source, and the failure labels, grouped by source (sorted fingerprints).

    Each source (:attr:`harness.data.EpisodeInfo.source`, the network that made the embeddings) gets its own
    projection (``projection`` with ``projection_params``) and scaler, fitted on its own rollouts: the
    label-free view used for the correlation heatmap and the signal traces. Unscored (warm-up) steps are NaN.
    ``progress`` wraps the iteration over sources (a progress bar).
    """
    from harness.info.projection import make_projection
    from harness.info.signals import rolloutset_metrics

    signals: list[np.ndarray] = []
    labels: list[int] = []
    for key in progress(sorted({info.source for info in rollouts.infos})):
        source = rollouts.filter(lambda info, key=key: info.source == key).load()
        fitted = make_projection(projection, **projection_params).fit(source, seed=seed)
        values = rolloutset_metrics(source, projection=fitted, metrics=METRICS)
        scaler = MetricScaler().fit(values)
        signals.extend(scaler.transform(v) for v in values)
        labels.extend(source.labels())
    return signals, np.asarray(labels)
