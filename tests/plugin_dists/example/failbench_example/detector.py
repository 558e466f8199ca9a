"""A detector in 30 lines: action embeddings that change unusually fast or unusually little (a freeze)."""

from __future__ import annotations

import numpy as np

from harness.contracts import Detector
from harness.data import RolloutSet


class ActionJerk(Detector):
    """Running mean of |z| of ‖e_t − e_{t−1}‖ (action embeddings), z-scored against training successes."""

    requires = ("action_emb",)

    def __init__(self, smoothing: float = 0.8) -> None:
        self.smoothing = smoothing

    def fit(self, train: RolloutSet, *, seed: int = 0) -> ActionJerk:
        changes = np.concatenate([_changes(rollout.action_emb) for rollout in train.successes()])
        self.mean_, self.std_ = float(changes.mean()), float(changes.std()) + 1e-8
        return self

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        return [_running_mean(np.abs(_changes(rollout.action_emb) - self.mean_) / self.std_, self.smoothing)
                for rollout in rollouts]


def _changes(embeddings: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.linalg.norm(np.diff(embeddings, axis=0), axis=1)]


def _running_mean(values: np.ndarray, smoothing: float) -> np.ndarray:
    out, mean = np.empty_like(values), 0.0
    for t, value in enumerate(values):
        out[t] = mean = smoothing * mean + (1 - smoothing) * value
    return out
