"""Late mean fusion of independently trained per-signal detectors.

The fused probability is the mean of the chosen signals' P(failure); the
fused score is that mean z-normalised with training statistics. A step where
a fused signal is unscored (NaN) has no fused score (NaN), and the training
statistics are pooled over the steps where every signal is scored. The
statistics are kept as the per-signal means and covariance of training
probabilities (pooled over steps), so any subset of signals can be fused
later, without retraining, with its exact training mean and spread.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Self

import numpy as np


class MeanFusion:
    """Mean-probability fusion over ``signals`` with subset-exact z-normalisation."""

    def fit(self, signals: Sequence[str], train_probabilities: Sequence[np.ndarray]) -> Self:
        """``train_probabilities``: one (T, m) array per training rollout, columns in ``signals`` order."""
        pooled = np.vstack(train_probabilities)
        pooled = pooled[np.isfinite(pooled).all(axis=1)]
        if len(pooled) == 0:
            raise ValueError("no training step where every signal is scored")
        self.signals_ = tuple(signals)
        self.mean_ = pooled.mean(axis=0)
        self.cov_ = np.atleast_2d(np.cov(pooled, rowvar=False, ddof=0))
        return self

    def to_state(self) -> dict[str, Any]:
        return {"signals": list(self.signals_), "mean": self.mean_.tolist(), "cov": self.cov_.tolist()}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> MeanFusion:
        fusion = cls()
        fusion.signals_ = tuple(state["signals"])
        fusion.mean_, fusion.cov_ = np.array(state["mean"]), np.array(state["cov"])
        return fusion

    def _columns(self, signals: Sequence[str] | None) -> list[int]:
        chosen = self.signals_ if signals is None else tuple(signals)
        unknown = [s for s in chosen if s not in self.signals_]
        if unknown or not chosen:
            raise ValueError(f"cannot fuse {list(chosen)}: trained signals are {list(self.signals_)}")
        return [self.signals_.index(s) for s in chosen]

    def statistics(self, signals: Sequence[str] | None = None) -> tuple[float, float]:
        """Training mean and standard deviation of the fused probability of ``signals`` (default: all)."""
        columns = self._columns(signals)
        mean = float(self.mean_[columns].mean())
        variance = float(self.cov_[np.ix_(columns, columns)].sum()) / len(columns) ** 2
        return mean, (np.sqrt(variance) if variance > 0 else 1.0)

    def fuse(self, probabilities: np.ndarray, signals: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(mean probability, z-normalised score)`` for (T, m) or (m,) probabilities in trained order."""
        columns = self._columns(signals)
        probability = np.asarray(probabilities)[..., columns].mean(axis=-1)
        mean, std = self.statistics(signals)
        return probability, (probability - mean) / std
