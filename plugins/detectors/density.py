"""Success-only novelty models on embeddings: random network distillation and a flow-matching density score.

Both learn from the steps of successful training rollouts only (no failure
data), standardise their inputs with those steps' per-dimension mean and
standard deviation, train in float32 with Adam and infer in float64 NumPy
(:mod:`harness.nets`), so one row scores the same alone or in a batch.

* :class:`RandomNetworkDistillation`: a frozen, randomly initialised target
  MLP and a trained predictor MLP of the same shape; the novelty of x is the
  squared prediction error ‖f̂(x) − f(x)‖² (``squared=False``: its square root).
* :class:`FlowMatchingDensity`: FAIL-Detect's logpZO. A velocity field v̂(x, t)
  is trained by rectified flow from data (t = 0) to noise (t = 1):
  x_t = x + t(ε − x), target ε − x. The score is ‖x + v̂(x, 0)‖², a one-step
  Euler push of x to the noise end, whose squared norm is −2 log N(z; 0, I)
  up to a constant. FAIL-Detect uses a 1-D convolutional UNet over a reshaped
  embedding; this uses an MLP velocity field (residual-free, SiLU, time as
  Fourier features), because embeddings here are plain vectors without the
  sequence structure the UNet's convolutions assume, and an MLP trains in
  seconds on two CPU cores.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np

from harness import nets
from harness.errors import NotFittedError


class _Standardised:
    """Shared plumbing: input standardisation, seeded mini-batch Adam training, float64 inference."""

    epochs: int
    batch_size: int
    learning_rate: float

    def _standardise(self, x: np.ndarray) -> np.ndarray:
        if not hasattr(self, "mean_"):
            raise NotFittedError(f"{type(self).__name__} is not fitted yet: call fit(success steps) first")
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.mean_):
            raise ValueError(f"{type(self).__name__} was fitted on {len(self.mean_)}-d inputs, got shape {x.shape}")
        return (x - self.mean_) / self.std_

    def _fit_scaler(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or len(x) < 2:
            raise ValueError(f"need at least 2 training rows (N, d), got shape {x.shape}")
        self.mean_ = x.mean(axis=0)
        std = x.std(axis=0)
        self.std_ = np.where(std > 1e-8, std, 1.0)
        return (x - self.mean_) / self.std_

    def _train(self, module: Any, data: np.ndarray, loss_of: Any, seed: int) -> list[float]:
        import torch

        generator = torch.Generator().manual_seed(seed)
        inputs = torch.as_tensor(data, dtype=torch.float32)
        optimizer = torch.optim.Adam(module.parameters(), lr=self.learning_rate)
        history = []
        for _ in range(self.epochs):
            order = torch.randperm(len(inputs), generator=generator)
            total = 0.0
            for start in range(0, len(order), self.batch_size):
                batch = inputs[order[start:start + self.batch_size]]
                loss = loss_of(batch, generator)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += loss.item() * len(batch)
            history.append(total / len(inputs))
        return history


class RandomNetworkDistillation(_Standardised):
    """RND novelty. Learned: ``mean_``, ``std_``, ``target_``/``predictor_`` (NumPy layers), ``history_``."""

    def __init__(self, hidden_size: int = 256, output_dim: int = 64, epochs: int = 30, batch_size: int = 256,
                 learning_rate: float = 1e-3, squared: bool = True) -> None:
        self.hidden_size = hidden_size
        self.output_dim = output_dim
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.squared = squared

    def fit(self, x: np.ndarray, *, seed: int = 0) -> Self:
        import torch

        data = self._fit_scaler(x)
        torch.manual_seed(seed)
        sizes = [data.shape[1], self.hidden_size, self.hidden_size, self.output_dim]
        target, predictor = nets.torch_mlp(sizes, "silu"), nets.torch_mlp(sizes, "silu")
        for parameter in target.parameters():
            parameter.requires_grad_(False)

        def loss_of(batch: Any, generator: Any) -> Any:
            return ((predictor(batch) - target(batch)) ** 2).sum(dim=1).mean()

        self.history_ = self._train(predictor, data, loss_of, seed)
        self.target_, self.predictor_ = nets.numpy_layers(target), nets.numpy_layers(predictor)
        return self

    def score_samples(self, x: np.ndarray) -> np.ndarray:
        """Novelty of each row of ``x`` (N, d)."""
        z = self._standardise(x)
        error = np.sum((nets.run(self.predictor_, z) - nets.run(self.target_, z)) ** 2, axis=1)
        return error if self.squared else np.sqrt(error)


class FlowMatchingDensity(_Standardised):
    """logpZO. Learned: ``mean_``, ``std_``, ``velocity_`` (NumPy layers), ``history_``."""

    def __init__(self, hidden_size: int = 256, n_layers: int = 3, time_features: int = 16, epochs: int = 30,
                 batch_size: int = 256, learning_rate: float = 1e-3) -> None:
        self.hidden_size = hidden_size
        self.n_layers = n_layers
        self.time_features = time_features
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate

    def _time_embedding(self, t: Any) -> Any:
        import torch

        frequencies = torch.arange(1, self.time_features // 2 + 1, dtype=t.dtype) * np.pi
        angles = t[:, None] * frequencies
        return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)

    def fit(self, x: np.ndarray, *, seed: int = 0) -> Self:
        import torch

        data = self._fit_scaler(x)
        torch.manual_seed(seed)
        dim = data.shape[1]
        velocity = nets.torch_mlp([dim + 2 * (self.time_features // 2)] + [self.hidden_size] * self.n_layers + [dim], "silu")

        def loss_of(batch: Any, generator: Any) -> Any:
            noise = torch.randn(batch.shape, generator=generator)
            t = torch.rand(len(batch), generator=generator)
            moved = batch + t[:, None] * (noise - batch)
            predicted = velocity(torch.cat([moved, self._time_embedding(t)], dim=1))
            return ((predicted - (noise - batch)) ** 2).mean()

        self.history_ = self._train(velocity, data, loss_of, seed)
        self.velocity_ = nets.numpy_layers(velocity)
        half = self.time_features // 2
        self.time_zero_ = np.concatenate([np.zeros(half), np.ones(half)])
        return self

    def score_samples(self, x: np.ndarray) -> np.ndarray:
        """‖x + v̂(x, 0)‖² of each (standardised) row of ``x`` (N, d); higher = less like the successes."""
        z = self._standardise(x)
        inputs = np.concatenate([z, np.broadcast_to(self.time_zero_, (len(z), len(self.time_zero_)))], axis=1)
        return np.sum((z + nets.run(self.velocity_, inputs)) ** 2, axis=1)
