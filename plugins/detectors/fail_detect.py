"""FAIL-Detect's success-only scores on the policy's state embedding: ``fail-detect`` (logpZO) and ``fail-detect-rnd``.

Both train on the steps of the *successful* training rollouts only (FAIL-Detect
trains on the policy's demonstrations, which are successes by construction)
and score each step on its own, with no accumulation; the harness's
functional CP band then gives the alarm, as in FAIL-Detect.

* ``fail-detect``: logpZO, ‖x + v̂(x, 0)‖² of a flow-matching velocity field
  on the standardised state embedding (:class:`~plugins.detectors.density.FlowMatchingDensity`).
* ``fail-detect-rnd``: random network distillation on the state embedding
  concatenated with the executed action, score = the L2 prediction error.
  FAIL-Detect's RND conditions a UNet over the action chunk on the
  observation embedding by FiLM; an MLP over the concatenation keeps the
  same inputs with a network that suits vectors.

Both are bound to the embedding dimensions they were trained on.
"""

from __future__ import annotations

from typing import Self

import numpy as np

from harness.contracts import Capabilities, Detector, StepRecord
from harness.data import RolloutSet
from plugins.detectors.density import FlowMatchingDensity, RandomNetworkDistillation

KINDS = ("logpzo", "rnd")


class FailDetectDetector(Detector):
    """``kind="logpzo"`` or ``"rnd"``; network size and training as in :mod:`plugins.detectors.density`.

    Learned: ``model_`` and ``bound_shapes_``.
    """

    requires = ("state_emb",)
    bound_fields = ("state_emb",)
    capabilities = Capabilities(streaming=True, fit_outcomes="successes")

    def __init__(self, kind: str = "logpzo", hidden_size: int = 256, epochs: int = 30, batch_size: int = 256,
                 learning_rate: float = 1e-3) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.kind = kind
        self.hidden_size = hidden_size
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate

    def _features(self, state_emb: np.ndarray, actions: np.ndarray) -> np.ndarray:
        if self.kind == "rnd":
            return np.concatenate([state_emb, actions], axis=-1)
        return state_emb

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        self._check_rollouts(train)
        successes = train.successes().load()
        if len(successes) == 0:
            raise ValueError("FAIL-Detect trains on successful rollouts only, and the training set has none")
        self._bind_shapes(train, ("state_emb", "actions") if self.kind == "rnd" else ("state_emb",))
        x = np.vstack([self._features(r.state_emb, r.actions) for r in successes])
        if self.kind == "rnd":
            model = RandomNetworkDistillation(hidden_size=self.hidden_size, epochs=self.epochs,
                                              batch_size=self.batch_size, learning_rate=self.learning_rate,
                                              squared=False)
        else:
            model = FlowMatchingDensity(hidden_size=self.hidden_size, epochs=self.epochs, batch_size=self.batch_size,
                                        learning_rate=self.learning_rate)
        self.model_ = model.fit(x, seed=seed)
        return self

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        self._check_shapes(rollouts)
        return [self.model_.score_samples(self._features(r.state_emb, r.actions)) for r in rollouts]

    def monitor(self, *, source: str | None = None) -> _StepScoreMonitor:
        """Scores each step on its own: the same number as :meth:`score` at that step."""
        self._check_fitted()
        return _StepScoreMonitor(self)


class _StepScoreMonitor:
    def __init__(self, detector: FailDetectDetector) -> None:
        self._detector = detector

    def reset(self) -> None:
        """Nothing to forget: each step is scored on its own."""

    def update(self, record: StepRecord) -> float:
        row = self._detector._features(np.asarray(record.state_emb)[None], np.asarray(record.action)[None])
        return float(self._detector.model_.score_samples(row)[0])
