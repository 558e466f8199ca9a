"""A detector in 60 lines: action embeddings that change unusually fast or unusually little (a freeze)."""

from __future__ import annotations

import numpy as np

from harness.contracts import Capabilities, Detector
from harness.data import RolloutSet
from harness.detect.diagnosis import Diagnosis


class EmbeddingJerk(Detector):
    """Running mean of |z| of ‖e_t − e_{t−1}‖ (action embeddings), z-scored against training successes."""

    requires = ("action_emb",)
    capabilities = Capabilities(signals=True, diagnosis=True, persistence=True, fit_outcomes="successes")
    signal_names = ("change_z",)

    def __init__(self, smoothing: float = 0.8, freeze_z: float = -0.8) -> None:
        self.smoothing = smoothing
        self.freeze_z = freeze_z

    def fit(self, train: RolloutSet, *, seed: int = 0) -> EmbeddingJerk:
        self._check_rollouts(train)
        changes = np.concatenate([_changes(rollout.action_emb) for rollout in train.successes()])
        self.mean_, self.std_ = float(changes.mean()), float(changes.std()) + 1e-8
        return self

    def normalised_signals(self, rollouts: RolloutSet) -> list[np.ndarray]:
        """Each step's change as a z-score, one (T, 1) array per rollout: the dashboard draws it."""
        self._check_fitted()
        self._check_rollouts(rollouts)
        return [((_changes(rollout.action_emb) - self.mean_) / self.std_)[:, None] for rollout in rollouts]

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return [_running_mean(np.abs(z[:, 0]), self.smoothing) for z in self.normalised_signals(rollouts)]

    def calibrate(self, calibration: RolloutSet, *, alpha: float) -> EmbeddingJerk:
        return self  # the diagnosis reads the signal against freeze_z; nothing to calibrate

    def diagnose(self, rollouts: RolloutSet) -> list[Diagnosis]:
        """'freeze' where the smoothed change sinks below freeze_z (the arm stops), else 'unknown'."""
        lowest = [float(_running_mean(z[:, 0], self.smoothing).min()) for z in self.normalised_signals(rollouts)]
        return [Diagnosis("freeze" if z < self.freeze_z else "unknown", {"change_z": z}, ("change_z",))
                for z in lowest]

    def get_state(self) -> dict[str, float]:
        return {"mean": self.mean_, "std": self.std_}

    def set_state(self, state: dict[str, float]) -> None:
        self.mean_, self.std_ = float(state["mean"]), float(state["std"])


def _changes(embeddings: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.linalg.norm(np.diff(embeddings, axis=0), axis=1)]


def _running_mean(values: np.ndarray, smoothing: float) -> np.ndarray:
    out, mean = np.empty_like(values), 0.0
    for t, value in enumerate(values):
        out[t] = mean = smoothing * mean + (1 - smoothing) * value
    return out
