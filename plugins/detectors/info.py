"""Tri-Info detectors: windowed information signals on a per-policy projection, GRUs, mean fusion.

Registered ids: ``tri-info`` (the triplet H(A), I(A;A'), I(S,S';A)),
``tri-info-8`` (all eight metrics fused) and ``info:<metric>`` (one metric alone).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from harness.data import RolloutSet
from harness.detect.pipeline import SignalFusionDetector, check_fusion
from harness.detect.signals import InfoSignals
from harness.info import TRIPLET


class TriInfoDetector(SignalFusionDetector):
    """The paper's detector. Parameters:

    * signals: ``metrics`` (default the triplet), ``window`` W, ``k``, ``warmup`` (``"full"``: scored from
      the first full window t = W − 1, NaN before, as the paper defines the metrics; ``"grow"``: a growing
      window from t = k + 1, outside the paper, see :mod:`harness.info.windows`);
    * projection: ``projection`` (``"vae"``, ``"pca"``, ``"none"``), ``latent_dim``, ``vae_epochs``,
      ``state_fields`` (state VAE modalities), ``unseen_source`` (see :mod:`harness.detect.signals`);
    * scaling: ``scaling`` (``"robust"`` median/IQR or ``"standard"`` z-score) and ``clip`` (bound on |z|),
      see :class:`~harness.info.MetricScaler`;
    * GRUs: ``hidden_size`` (256 in-domain, 32 out-of-distribution), ``epochs`` (at most, with early
      stopping), ``batch_size``, ``learning_rate``, ``weight_decay``, ``dropout``, ``validation_fraction``
      and ``patience`` (early stopping, off by default: ``validation_fraction > 0`` turns it on),
      ``min_updates``, ``truncation`` (steps of backpropagation per update; ``None``, the default: whole
      rollouts), ``memory_horizon`` (chrono initialisation of the update gates, memories spread over 2 …
      40 steps by default; ``None``: torch's) and ``input_init`` (``"torch"``, the default: torch's input
      weights, U(±1/√hidden); ``"fan_in"``: variance 1 / input_dim, a measured option), see :mod:`harness.detect.gru`;
    * fusion: ``fusion`` (``"select"``, the default: of ``"late"``, the paper's mean of one GRU per signal,
      ``"late+joint"`` and ``"joint"``, the one with the best AUC on held-out training rollouts, see
      :class:`~harness.detect.pipeline.SignalFusionDetector`; outside the paper, which always fuses late) and
      ``selection_fraction`` (the held-out share of the training rollouts under ``"select"``);
    * ``fuse``: members to fuse (default: those of ``fusion``); ``diagnosis_threshold``: τ of the mode rules.
    """

    requires = ("state_emb", "action_emb")

    def __init__(self, metrics: Sequence[str] = TRIPLET, window: int = 30, k: int = 5, warmup: str = "full",
                 projection: str = "vae", latent_dim: int = 7, vae_epochs: int = 30,
                 state_fields: Sequence[str] = ("state_emb",), unseen_source: str = "error", scaling: str = "robust",
                 clip: float | None = 5.0, hidden_size: int = 256, epochs: int = 50, batch_size: int = 16,
                 learning_rate: float = 1e-3, weight_decay: float = 1e-4, dropout: float = 0.1,
                 validation_fraction: float = 0.0, patience: int = 10, min_updates: int = 0,
                 truncation: int | None = None, memory_horizon: int | None = 40, input_init: str = "torch",
                 fusion: str = "select", selection_fraction: float = 0.25, fuse: Sequence[str] | None = None,
                 diagnosis_threshold: float = 2.0) -> None:
        self.metrics = tuple(metrics)
        self.window = window
        self.k = k
        self.warmup = warmup
        self.projection = projection
        self.latent_dim = latent_dim
        self.vae_epochs = vae_epochs
        self.state_fields = tuple(state_fields)
        self.unseen_source = unseen_source
        self.scaling = scaling
        self.clip = clip
        self.hidden_size = hidden_size
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.dropout = dropout
        self.validation_fraction = validation_fraction
        self.patience = patience
        self.min_updates = min_updates
        self.truncation = truncation
        self.memory_horizon = memory_horizon
        self.input_init = input_init
        self.fusion = fusion
        self.selection_fraction = selection_fraction
        check_fusion(fusion, selection_fraction)
        self.fuse = None if fuse is None else tuple(fuse)
        self.diagnosis_threshold = diagnosis_threshold
        InfoSignals.of(self)  # validates metrics, window and k now

    @property
    def signal_names(self) -> tuple[str, ...]:
        return self.metrics

    def _fit_signals(self, train: RolloutSet, seed: int) -> None:
        self.signals_ = InfoSignals.of(self).fit(train, seed=seed)

    def _signals(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return self.signals_.compute(rollouts)

    def _signal_stream(self, source: str | None) -> Any:
        return self.signals_.stream(source)

    def fit_notes(self) -> dict[str, str]:
        """How each source's projection came about (see :meth:`harness.detect.signals.InfoSignals.routes`) and,
        unless it is late, what the fusion fuses."""
        return {**(self.signals_.routes() if hasattr(self, "signals_") else {}), **self.fusion_notes()}

    def _signal_state(self) -> dict[str, Any]:
        return self.signals_.to_state()

    def _load_signal_state(self, state: dict[str, Any]) -> None:
        self.signals_ = InfoSignals.of(self).load_state(state)

    def _check_rollouts(self, rollouts: RolloutSet) -> None:
        super()._check_rollouts(rollouts)
        rollouts.require(self.state_fields, by=type(self).__name__)
