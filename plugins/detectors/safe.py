"""SAFE (Gu et al. 2025) on the policy's per-step ``latent``: ``safe-mlp`` and ``safe-lstm``.

Both learn from rollout outcomes only; there are no per-step failure labels.

* ``safe-mlp``: an MLP D → hidden → … → 1 with a sigmoid, applied to each step
  on its own; the score is the cumulative sum s_t = Σ_{τ≤t} p_τ. The loss of a
  rollout is the mean over its steps of s_t for a success and of −s_t for a
  failure, which pushes success curves to 0 and failure curves up.
* ``safe-lstm``: a causal one-layer LSTM (hidden 256) with a linear head and a
  sigmoid; the score is p_t, trained with the per-step binary cross-entropy
  against the rollout's label broadcast to every step.

Shared training (baselines.md §1.4): per-rollout losses are aggregated with the
class weights w = N / (n_class + 1) as (w_fail Σ_fail L + w_succ Σ_succ L) / B,
plus an explicit L2 penalty λ Σ θ² over the non-bias parameters (not
optimizer weight decay); Adam with no schedule, clipping or early stopping.
SAFE trains 1000 epochs of whole-rollout batches. The CPU defaults here are
fewer epochs over batches of 64 rollouts (SAFE's own OpenVLA setting), which
take more optimizer steps per epoch; λ = 0.01 is from SAFE's sweep grid.
The latent is z-scored with the training steps' statistics (SAFE's optional
``normalize_hidden_states``), which keeps one λ meaningful across policies.
"""

from __future__ import annotations

from typing import Any, ClassVar, Self

import numpy as np

from harness import nets
from harness.contracts import Capabilities, Detector, StepRecord
from harness.data import RolloutSet
from harness.detect.gru import padded_batch

ARCHITECTURES = ("mlp", "lstm")
LATENT_HINT = ("SAFE reads the policy's per-step latent (by default its action embedding): collect with a policy "
               "adapter that records it")


def _module(architecture: str, input_dim: int, hidden_size: int, n_layers: int) -> Any:
    from torch import nn

    if architecture == "mlp":
        return nets.torch_mlp([input_dim] + [hidden_size] * (n_layers - 1) + [1])

    class LSTMHead(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lstm = nn.LSTM(input_dim, hidden_size, batch_first=True)
            self.head = nn.Linear(hidden_size, 1)

        def forward(self, inputs, state=None):
            hidden, state = self.lstm(inputs, state)
            return self.head(hidden).squeeze(-1), state

    return LSTMHead()


class SafeDetector(Detector):
    """SAFE on ``latent``. ``architecture``: ``"mlp"`` (cumulative score) or ``"lstm"``.

    ``n_layers`` counts the MLP's linear layers (2: D → hidden → 1). Learned:
    ``model_`` (torch, float32), ``mean_``/``std_`` (latent statistics),
    ``class_weights_`` (failure, success), ``history_`` (loss per epoch) and
    ``bound_shapes_``.
    """

    requires = ("latent",)
    bound_fields = ("latent",)
    capabilities = Capabilities(streaming=True)
    field_hints: ClassVar[dict[str, str]] = {"latent": LATENT_HINT}

    def __init__(self, architecture: str = "mlp", hidden_size: int = 256, n_layers: int = 2, epochs: int = 100,
                 batch_size: int = 64, learning_rate: float = 1e-3, l2: float = 0.01, standardize: bool = True) -> None:
        if architecture not in ARCHITECTURES:
            raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {architecture!r}")
        if n_layers < 1:
            raise ValueError(f"n_layers must be at least 1, got {n_layers}")
        self.architecture = architecture
        self.hidden_size = hidden_size
        self.n_layers = n_layers
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.l2 = l2
        self.standardize = standardize

    def _inputs(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return [(np.asarray(r.latent, dtype=np.float64) - self.mean_) / self.std_ for r in rollouts]

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        import torch

        self._check_rollouts(train)
        train = train.load()
        self._bind_shapes(train)
        pooled = np.vstack([r.latent for r in train]).astype(np.float64)
        self.mean_ = pooled.mean(axis=0) if self.standardize else np.zeros(pooled.shape[1])
        std = pooled.std(axis=0)
        self.std_ = np.where(std > 1e-8, std, 1.0) if self.standardize else np.ones(pooled.shape[1])
        inputs = self._inputs(train)
        labels = train.labels().astype(np.float64)
        n = len(labels)
        self.class_weights_ = (n / (labels.sum() + 1), n / ((1 - labels).sum() + 1))
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        self.model_ = _module(self.architecture, pooled.shape[1], self.hidden_size, self.n_layers)
        optimizer = torch.optim.Adam(self.model_.parameters(), lr=self.learning_rate)
        penalised = [p for name, p in self.model_.named_parameters() if "bias" not in name]
        self.history_: list[float] = []
        for _ in range(self.epochs):
            order = torch.randperm(n, generator=generator).numpy()
            total = 0.0
            for start in range(0, n, self.batch_size):
                rows = order[start:start + self.batch_size]
                loss = self._loss([inputs[i] for i in rows], labels[rows])
                loss = loss + self.l2 * sum((p ** 2).sum() for p in penalised)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += loss.item() * len(rows)
            self.history_.append(total / n)
        self.model_.eval()
        self._inference = None
        return self

    def _loss(self, sequences: list[np.ndarray], labels: np.ndarray) -> Any:
        import torch

        batch, mask = padded_batch(sequences, torch.float32)
        failed = torch.as_tensor(labels, dtype=torch.float32)
        if self.architecture == "mlp":
            p = torch.sigmoid(self.model_(batch).squeeze(-1)) * mask
            cumulative = torch.cumsum(p, dim=1)
            per_step = torch.where(failed[:, None] > 0, -cumulative, cumulative)
        else:
            logits, _ = self.model_(batch)
            per_step = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, failed[:, None].expand_as(logits), reduction="none")
        per_rollout = (per_step * mask).sum(dim=1) / mask.sum(dim=1)
        w_fail, w_succ = self.class_weights_
        weights = torch.where(failed > 0, w_fail, w_succ)
        return (weights * per_rollout).sum() / len(sequences)

    def _inference_model(self) -> Any:
        """Float64 inference: NumPy layers of the MLP, or a float64 copy of the LSTM (built once)."""
        import copy

        if getattr(self, "_inference", None) is None:
            self._inference = (nets.numpy_layers(self.model_) if self.architecture == "mlp"
                               else copy.deepcopy(self.model_).double().eval())
        return self._inference

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        self._check_shapes(rollouts)
        return [self._score_one(x) for x in self._inputs(rollouts)]

    def _score_one(self, x: np.ndarray) -> np.ndarray:
        if self.architecture == "mlp":
            return np.cumsum(_sigmoid(nets.run(self._inference_model(), x)[:, 0]))
        import torch

        with torch.no_grad():
            logits, _ = self._inference_model()(torch.as_tensor(x[None]))
        return _sigmoid(logits[0].numpy())

    def monitor(self, *, source: str | None = None) -> _SafeMonitor:
        """Streams the score: the running sum of the MLP's probabilities, or the LSTM carried step to step."""
        self._check_fitted()
        return _SafeMonitor(self)


class _SafeMonitor:
    def __init__(self, detector: SafeDetector) -> None:
        self._detector = detector
        self.reset()

    def reset(self) -> None:
        self._total = 0.0
        self._state: Any = None

    def update(self, record: StepRecord) -> float:
        detector = self._detector
        x = (np.asarray(record.latent, dtype=np.float64)[None] - detector.mean_) / detector.std_
        if detector.architecture == "mlp":
            self._total += float(_sigmoid(nets.run(detector._inference_model(), x)[0, 0]))
            return self._total
        import torch

        with torch.no_grad():
            logits, self._state = detector._inference_model()(torch.as_tensor(x[None]), self._state)
        return float(_sigmoid(logits[0, 0].numpy()))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))

