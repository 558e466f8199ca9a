"""Tri-Info signal extraction for detectors: a projection per policy, then the windowed metrics.

The projection is fitted per policy on training rollouts only (the paper's
per-model VAE). Rollouts of a policy the detector has not seen are handled
by ``unseen_policy``: ``"error"`` (default) refuses with a clear message;
``"fit"`` fits a projection on those rollouts themselves (unsupervised, labels
unused; transductive, so their signals then depend on which rollouts of that
policy are scored together). Cross-model protocols choose ``"fit"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Self

import numpy as np

from harness.contracts import StepRecord
from harness.data import RolloutSet
from harness.errors import NotFittedError
from harness.info import (
    METRICS,
    Projection,
    SignalCache,
    WindowedMetrics,
    make_projection,
    rolloutset_metrics,
)
from harness.info.metrics import check_metrics
from harness.info.projection import projection_from_state, projection_state
from harness.info.windows import check_window

UNSEEN_POLICY = ("error", "fit")


class InfoSignals:
    """Fitted per-policy projections plus the (window, k, metrics) of the windowed estimators."""

    def __init__(self, metrics: Sequence[str] = METRICS, window: int = 30, k: int = 5, projection: str = "vae",
                 latent_dim: int = 7, vae_epochs: int = 30, state_fields: Sequence[str] = ("state_emb",),
                 unseen_policy: str = "error", cache: SignalCache | None = None) -> None:
        self.metrics = check_metrics(metrics)
        self.window, self.k = check_window(window, k)
        if unseen_policy not in UNSEEN_POLICY:
            raise ValueError(f"unseen_policy must be one of {UNSEEN_POLICY}, got {unseen_policy!r}")
        self.projection = projection
        self.latent_dim = latent_dim
        self.vae_epochs = vae_epochs
        self.state_fields = tuple(state_fields)
        self.unseen_policy = unseen_policy
        self.cache = cache
        self.seed = 0
        self.projections: dict[str, Projection] = {}

    @classmethod
    def of(cls, detector: Any) -> InfoSignals:
        """An unfitted extractor configured from a detector's parameters of the same names.

        Reads ``metrics``, ``window``, ``k``, ``projection``, ``latent_dim``,
        ``vae_epochs``, ``unseen_policy`` and, when the detector has it, ``state_fields``.
        """
        return cls(detector.metrics, detector.window, detector.k, detector.projection, detector.latent_dim,
                   detector.vae_epochs, getattr(detector, "state_fields", ("state_emb",)), detector.unseen_policy)

    def _new_projection(self) -> Projection:
        params: dict[str, Any] = {"state_fields": self.state_fields}
        if self.projection != "none":
            params["latent_dim"] = self.latent_dim
        if self.projection == "vae":
            params["epochs"] = self.vae_epochs
        return make_projection(self.projection, **params)

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        self.seed = seed
        self.projections = {}
        for policy in sorted({info.policy for info in train.infos}):
            self.projections[policy] = self._new_projection().fit(train.filter(policy=policy), seed=seed)
        return self

    def projection_for(self, policy: str, rollouts: RolloutSet | None = None) -> Projection:
        """The fitted projection of ``policy`` (fitted now on ``rollouts`` when unseen and allowed)."""
        if not self.projections:
            raise NotFittedError("the signal extractor is not fitted yet")
        if policy not in self.projections:
            if self.unseen_policy == "error" or rollouts is None:
                raise ValueError(f"no projection was trained for policy {policy!r} (trained: "
                                 f"{sorted(self.projections)}); train on its rollouts, or set "
                                 f"unseen_policy='fit' to fit one on the rollouts being scored")
            self.projections[policy] = self._new_projection().fit(rollouts.filter(policy=policy), seed=self.seed)
        return self.projections[policy]

    def compute(self, rollouts: RolloutSet) -> list[np.ndarray]:
        """Raw metric arrays (T, m), NaN during warm-up, for each rollout in order."""
        out: list[np.ndarray | None] = [None] * len(rollouts)
        for policy in sorted({info.policy for info in rollouts.infos}):
            rows = [i for i, info in enumerate(rollouts.infos) if info.policy == policy]
            subset = rollouts.filter(policy=policy)
            values = rolloutset_metrics(subset, window=self.window, k=self.k, metrics=self.metrics,
                                        projection=self.projection_for(policy, subset), cache=self.cache)
            for row, value in zip(rows, values):
                out[row] = value
        return out  # type: ignore[return-value]

    def stream(self, policy: str) -> StreamingSignals:
        """A per-step extractor for one policy, equal to :meth:`compute` at every step."""
        return StreamingSignals(self.projection_for(policy), WindowedMetrics(self.window, self.k, self.metrics),
                                self.state_fields)

    def to_state(self) -> dict[str, Any]:
        return {"seed": self.seed, "projections": {policy: projection_state(p) for policy, p in self.projections.items()}}

    def load_state(self, state: dict[str, Any]) -> Self:
        self.seed = state["seed"]
        self.projections = {policy: projection_from_state(p) for policy, p in state["projections"].items()}
        return self


class StreamingSignals:
    """Projects one step's embeddings and updates the streaming estimators.

    The state modalities are the record's ``state_emb`` and, for other
    ``state_fields`` (``obs_state``), the keyword values passed alongside.
    """

    def __init__(self, projection: Projection, estimators: WindowedMetrics, state_fields: Sequence[str]) -> None:
        self._projection = projection
        self._estimators = estimators
        self._fields = tuple(state_fields)
        self._extra_fields = [name for name in self._fields if name != "state_emb"]

    def reset(self) -> None:
        self._estimators.reset()

    def update(self, record: StepRecord, extra: dict[str, np.ndarray]) -> np.ndarray:
        missing = [name for name in self._extra_fields if name not in extra]
        if missing:
            raise ValueError(f"the projection also needs {missing} at every step; pass them as keywords to step()")
        rows = [np.asarray(record.state_emb if name == "state_emb" else extra[name], dtype=np.float64).reshape(1, -1)
                for name in self._fields]
        state, action = self._projection.project(rows, np.asarray(record.action_emb, dtype=np.float64).reshape(1, -1))
        return self._estimators.update(state[0], action[0])
