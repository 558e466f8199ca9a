"""Memoryless baselines on the information metrics: ``logreg`` (per-step metrics) and ``tri-info-summary``.

Both read the same signals as Tri-Info (the projection per source and the
windowed metrics, scored from the first full window) and fit scikit-learn's
LogisticRegression (lbfgs, C = 1) on every scored rollout-step:

* ``logreg``: the step's scaled metrics, the paper's single-step baseline;
* ``tri-info-summary``: a causal running summary of the scaled metrics, the
  mean, minimum, maximum and standard deviation over the scored steps so far
  (4 features per metric). It is the sanity floor of ``tri-info``: the same
  signals, with the simplest possible memory, so the GRU pipeline must do at
  least as well, or something in it is losing information.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harness.contracts import Detector
from harness.data import RolloutSet
from plugins.detectors.step_logreg import fit_step_logreg, predict_steps
from harness.detect.signals import InfoSignals
from harness.info import TRIPLET, MetricScaler


def running_summary(values: np.ndarray) -> np.ndarray:
    """Per step t, the mean, min, max and std of each column over the scored (finite) steps ≤ t: (T, 4m).

    A row is NaN where step t itself is unscored.
    """
    values = np.asarray(values, dtype=np.float64)
    scored = np.isfinite(values)
    filled = np.where(scored, values, 0.0)
    count = np.cumsum(scored, axis=0)
    safe = np.maximum(count, 1)
    mean = np.cumsum(filled, axis=0) / safe
    variance = np.maximum(np.cumsum(filled ** 2, axis=0) / safe - mean ** 2, 0.0)
    low = np.fmin.accumulate(np.where(scored, values, np.nan), axis=0)
    high = np.fmax.accumulate(np.where(scored, values, np.nan), axis=0)
    out = np.concatenate([mean, low, high, np.sqrt(variance)], axis=1)
    out[~scored.all(axis=1)] = np.nan
    return out


class LogRegDetector(Detector):
    """Per-step P(failure) from LogisticRegression(lbfgs, C=1) on scaled metrics ``metrics``.

    ``summary=True`` (the ``tri-info-summary`` id) feeds it the running summary of the metrics
    (:func:`running_summary`) instead of the step's own values. Signal parameters as in ``tri-info``.
    """

    requires = ("state_emb", "action_emb")

    def __init__(self, metrics: Sequence[str] = TRIPLET, window: int = 30, k: int = 5, warmup: str = "full",
                 projection: str = "vae", latent_dim: int = 7, vae_epochs: int = 30, unseen_source: str = "error",
                 scaling: str = "robust", clip: float | None = 5.0, summary: bool = False) -> None:
        self.metrics = tuple(metrics)
        self.window = window
        self.k = k
        self.warmup = warmup
        self.projection = projection
        self.latent_dim = latent_dim
        self.vae_epochs = vae_epochs
        self.unseen_source = unseen_source
        self.scaling = scaling
        self.clip = clip
        self.summary = summary
        InfoSignals.of(self)  # validates metrics, window, k and warmup now
        MetricScaler(scaling, clip)

    def _features(self, raw: list[np.ndarray]) -> list[np.ndarray]:
        scaled = [self.scaler_.transform(values) for values in raw]
        return [running_summary(values) for values in scaled] if self.summary else scaled

    def fit(self, train: RolloutSet, *, seed: int = 0) -> LogRegDetector:
        self._check_rollouts(train)
        train = train.load()
        self.signals_ = InfoSignals.of(self).fit(train, seed=seed)
        raw = self.signals_.compute(train)
        self.scaler_ = MetricScaler(self.scaling, self.clip).fit(raw)
        self.model_ = fit_step_logreg(self._features(raw), train.labels())
        return self

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        return [predict_steps(self.model_, features) for features in self._features(self.signals_.compute(rollouts))]

    def fit_notes(self) -> dict[str, str]:
        """How each source's projection came about."""
        return self.signals_.routes() if hasattr(self, "signals_") else {}
