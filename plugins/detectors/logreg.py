"""``logreg``: the memoryless per-step baseline on a chosen subset of the information metrics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harness.contracts import Detector
from harness.data import RolloutSet
from harness.detect.logreg import fit_step_logreg
from harness.detect.signals import InfoSignals
from harness.info import TRIPLET, MetricScaler


class LogRegDetector(Detector):
    """Per-step P(failure) from LogisticRegression(lbfgs, C=1) on z-normalised metrics ``metrics``."""

    requires = ("state_emb", "action_emb")

    def __init__(self, metrics: Sequence[str] = TRIPLET, window: int = 30, k: int = 5, projection: str = "vae",
                 latent_dim: int = 7, vae_epochs: int = 30, unseen_policy: str = "error") -> None:
        self.metrics = tuple(metrics)
        self.window = window
        self.k = k
        self.projection = projection
        self.latent_dim = latent_dim
        self.vae_epochs = vae_epochs
        self.unseen_policy = unseen_policy
        InfoSignals.of(self)  # validates metrics, window and k now

    def fit(self, train: RolloutSet, *, seed: int = 0) -> LogRegDetector:
        self._check_rollouts(train)
        train = train.load()
        self.signals_ = InfoSignals.of(self).fit(train, seed=seed)
        raw = self.signals_.compute(train)
        self.scaler_ = MetricScaler().fit(raw)
        self.model_ = fit_step_logreg([self.scaler_.transform(v) for v in raw], train.labels())
        return self

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        return [self.model_.predict_proba(self.scaler_.transform(v))[:, 1] for v in self.signals_.compute(rollouts)]
