"""Tri-Info signal extraction for detectors: a projection per source, then the windowed metrics.

Learned projections (the paper's per-model VAE) are fitted per *source* on
training rollouts only, a source being the network and setting that produced
the embeddings (:attr:`harness.data.EpisodeInfo.source`: policy plugin,
checkpoint content hash, options, env), never the display name: two
separately trained networks called ``act`` have unrelated feature spaces.

Rollouts of a source the detector was not trained on are handled by
``unseen_source``, and :meth:`InfoSignals.routes` says which route each
source took:

* ``"error"`` (default) refuses with a clear message;
* ``"fit"`` refits a projection on those rollouts themselves (unsupervised,
  labels unused; transductive, so their signals then depend on which
  rollouts of that source are scored together). Out-of-distribution protocols choose it;
* ``"transfer"`` applies a training source's projection unchanged: the one
  of the same policy name and task, else of the same policy name, else the
  first in sorted order, whose input dimensions match.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Self

import numpy as np

from harness.contracts import StepRecord
from harness.data import EpisodeInfo, RolloutSet
from harness.detect.pipeline import resolve_source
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
from harness.info.projection_cache import fit_projection
from harness.info.windows import check_warmup, check_window

UNSEEN_SOURCE = ("error", "fit", "transfer")


class InfoSignals:
    """Fitted per-source projections plus the (window, k, metrics, warm-up) of the windowed estimators."""

    def __init__(self, metrics: Sequence[str] = METRICS, window: int = 30, k: int = 5, projection: str = "vae",
                 latent_dim: int = 7, vae_epochs: int = 30, state_fields: Sequence[str] = ("state_emb",),
                 unseen_source: str = "error", warmup: str = "full", cache: SignalCache | None = None) -> None:
        self.metrics = check_metrics(metrics)
        self.window, self.k = check_window(window, k)
        if unseen_source not in UNSEEN_SOURCE:
            raise ValueError(f"unseen_source must be one of {UNSEEN_SOURCE}, got {unseen_source!r}")
        self.projection = projection
        self.latent_dim = latent_dim
        self.vae_epochs = vae_epochs
        self.state_fields = tuple(state_fields)
        self.unseen_source = unseen_source
        self.warmup = check_warmup(warmup)
        self.cache = cache
        self.seed = 0
        self.projections: dict[str, Projection] = {}
        self.names: dict[str, tuple[str, str]] = {}
        self.shapes: dict[str, dict[str, tuple[int, ...]]] = {}
        self._routes: dict[str, str] = {}

    @classmethod
    def of(cls, detector: Any) -> InfoSignals:
        """An unfitted extractor configured from a detector's parameters of the same names.

        Reads ``metrics``, ``window``, ``k``, ``projection``, ``latent_dim``,
        ``vae_epochs``, ``unseen_source``, ``warmup`` and, when the detector has it, ``state_fields``.
        """
        return cls(detector.metrics, detector.window, detector.k, detector.projection, detector.latent_dim,
                   detector.vae_epochs, getattr(detector, "state_fields", ("state_emb",)), detector.unseen_source,
                   detector.warmup)

    def _new_projection(self) -> Projection:
        params: dict[str, Any] = {"state_fields": self.state_fields}
        if self.projection != "none":
            params["latent_dim"] = self.latent_dim
        if self.projection == "vae":
            params["epochs"] = self.vae_epochs
        return make_projection(self.projection, **params)

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        self.seed = seed
        self.projections, self.names, self.shapes, self._routes = {}, {}, {}, {}
        for source, subset in _by_source(train):
            self.projections[source] = fit_projection(self._new_projection(), subset, seed=seed)
            self.names[source] = _name(subset.infos[0])
            self.shapes[source] = self._input_shapes(subset)
            self._routes[source] = "fitted on the training rollouts"
        return self

    def routes(self) -> dict[str, str]:
        """How each source's projection came about (fitted on training rollouts, refitted, transferred)."""
        return dict(self._routes)

    def projection_for(self, source: str, rollouts: RolloutSet | None = None) -> Projection:
        """The projection of ``source``: fitted, or made now for an unseen source as ``unseen_source`` says."""
        if not self.projections:
            raise NotFittedError("the signal extractor is not fitted yet")
        if source in self.projections:
            return self.projections[source]
        if self.unseen_source == "error" or rollouts is None:
            raise ValueError(f"no projection was trained for source {source!r} (trained: {sorted(self.projections)}"
                             f"); train on its rollouts, or set unseen_source='fit' (refit on the rollouts being "
                             f"scored) or 'transfer' (apply a training source's projection)")
        info = rollouts.infos[0]
        if self.unseen_source == "fit":
            self.projections[source] = fit_projection(self._new_projection(), rollouts, seed=self.seed)
            self._routes[source] = "refitted on its own (scored) rollouts, label-free"
        else:
            donor = self._donor(info, rollouts)
            self.projections[source] = self.projections[donor]
            self._routes[source] = f"transferred from {donor}"
        self.names[source] = _name(info)
        return self.projections[source]

    def _input_shapes(self, rollouts: RolloutSet) -> dict[str, tuple[int, ...]]:
        return {name: rollouts.shape(name) for name in dict.fromkeys(("action_emb", *self.state_fields))}

    def _donor(self, info: EpisodeInfo, rollouts: RolloutSet) -> str:
        shapes = self._input_shapes(rollouts)
        matching = [s for s in self.shapes if self.shapes[s] == shapes]
        if not matching:
            raise ValueError(f"unseen_source='transfer': no training source has the embedding shapes {shapes} of "
                             f"{info.source!r}; use unseen_source='fit'")
        rank = {s: (self.names[s] != _name(info), self.names[s][0] != info.policy, s) for s in matching}
        return min(matching, key=rank.__getitem__)

    def compute(self, rollouts: RolloutSet) -> list[np.ndarray]:
        """Raw metric arrays (T, m), NaN on unscored (warm-up) steps, for each rollout in order."""
        out: list[np.ndarray | None] = [None] * len(rollouts)
        for source, subset in _by_source(rollouts):
            rows = [i for i, info in enumerate(rollouts.infos) if info.source == source]
            values = rolloutset_metrics(subset, window=self.window, k=self.k, metrics=self.metrics,
                                        projection=self.projection_for(source, subset), cache=self.cache,
                                        warmup=self.warmup)
            for row, value in zip(rows, values):
                out[row] = value
        return out  # type: ignore[return-value]

    def resolve(self, requested: str | None) -> str:
        """The source a monitor serves (see :func:`harness.detect.pipeline.resolve_source`)."""
        return resolve_source(requested, {source: name[0] for source, name in self.names.items()
                                          if source in self.shapes})

    def stream(self, source: str | None) -> StreamingSignals:
        """A per-step extractor for one source, equal to :meth:`compute` at every step."""
        return StreamingSignals(self.projection_for(self.resolve(source)),
                                WindowedMetrics(self.window, self.k, self.metrics, self.warmup), self.state_fields)

    def to_state(self) -> dict[str, Any]:
        return {"seed": self.seed, "projections": {s: projection_state(p) for s, p in self.projections.items()},
                "names": {s: list(name) for s, name in self.names.items()},
                "shapes": {s: {f: list(v) for f, v in shape.items()} for s, shape in self.shapes.items()},
                "routes": self._routes}

    def load_state(self, state: dict[str, Any]) -> Self:
        self.seed = state["seed"]
        self.projections = {s: projection_from_state(p) for s, p in state["projections"].items()}
        self.names = {s: tuple(name) for s, name in state["names"].items()}
        self.shapes = {s: {f: tuple(v) for f, v in shape.items()} for s, shape in state["shapes"].items()}
        self._routes = dict(state["routes"])
        return self


def _by_source(rollouts: RolloutSet) -> list[tuple[str, RolloutSet]]:
    """The rollouts grouped by source fingerprint, in sorted order."""
    return [(source, rollouts.filter(lambda info, source=source: info.source == source))
            for source in sorted({info.source for info in rollouts.infos})]


def _name(info: EpisodeInfo) -> tuple[str, str]:
    return info.policy, info.task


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
        if self._extra_fields:
            missing = [name for name in self._extra_fields if name not in extra]
            if missing:
                raise ValueError(f"the projection also needs {missing} at every step; pass them as keywords to "
                                 "step()")
        rows = [np.asarray(record.state_emb if name == "state_emb" else extra[name]).reshape(1, -1)
                for name in self._fields]
        state, action = self._projection.project(rows, np.asarray(record.action_emb).reshape(1, -1))
        return self._estimators.update(state[0], action[0])
