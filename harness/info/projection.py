"""Projections of state and action embeddings into the low-dimensional space the k-NN estimators see.

k-NN estimators degrade in high dimensions, so the paper compresses each
embedding to d_z = 7 with a per-policy VAE and estimates on posterior means.
Three interchangeable options, for the ablation:

* ``"vae"`` (:class:`VAEProjection`): the architecture of the paper's table
  "vae_arch". Action VAE: Linear→500, LeakyReLU, Linear 500→500, LeakyReLU,
  mean and log-variance heads 500→d_z. State VAE, one branch per modality
  (``state_fields``): Linear→min(512, in/4), LayerNorm + LeakyReLU + Dropout,
  Linear→16; the branches are concatenated, then Linear(16·n_mod→64) +
  LayerNorm + LeakyReLU, then heads 64→d_z. Decoders mirror the encoders and
  end in a sigmoid, reconstructing inputs min-max scaled with training
  statistics. Loss: squared error (summed over features) + beta·KL. The
  paper gives no KL weight; the default beta = 0.01 keeps the posterior means
  informative (with beta = 1 they collapse towards a constant on our data,
  which flattens every information signal).
* ``"pca"`` (:class:`PCAProjection`): principal components fitted on training rows.
* ``"none"`` (:class:`IdentityProjection`): the raw embeddings.

A projection is fitted on training rollouts only, per policy (the detector
keeps one per policy), and saved with the detector.

The learned projections snap their outputs to float32 precision, so that
repeated embeddings (a frozen robot) stay exact ties. The VAE's encoders run
through :class:`harness.nets.SingleMLP`, row by row with float32 matrix
products (the precision they train in), so a whole rollout and one step at a
time give the same values bit for bit and the k-NN estimators see identical
inputs offline and online. PCA is a float64 matrix product, snapped the same
way.
"""

from __future__ import annotations

import math

import os
from collections.abc import Sequence
from typing import Any, Protocol, Self, runtime_checkable

import numpy as np

from harness.data import MissingFieldError, Rollout, RolloutSet
from harness.errors import NotFittedError


@runtime_checkable
class Projection(Protocol):
    """Maps embeddings to ``(states[T, ds], actions[T, da])`` for the estimators.

    ``project`` works on any number of rows (one row for an online monitor)
    and gives the same numbers row by row as for a whole rollout;
    ``transform`` applies it to a rollout's ``state_fields`` and ``action_emb``.
    """

    state_fields: tuple[str, ...]

    def fit(self, rollouts: RolloutSet, *, seed: int = 0) -> Self: ...

    def project(self, modalities: Sequence[np.ndarray], actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def transform(self, rollout: Rollout) -> tuple[np.ndarray, np.ndarray]: ...


def _state_rows(rollout: Rollout, fields: Sequence[str]) -> list[np.ndarray]:
    missing = [name for name in fields if not rollout.has(name)]
    if missing:
        raise MissingFieldError("is needed by the state projection but missing", episode_id=rollout.episode_id,
                                field=missing[0])
    return [np.asarray(getattr(rollout, name), dtype=np.float64) for name in fields]


class IdentityProjection:
    """The raw embeddings (state fields concatenated), as float64."""

    def __init__(self, state_fields: Sequence[str] = ("state_emb",)) -> None:
        self.state_fields = tuple(state_fields)

    def fit(self, rollouts: RolloutSet, *, seed: int = 0) -> Self:
        return self

    def project(self, modalities: Sequence[np.ndarray], actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        states = modalities[0] if len(modalities) == 1 else np.hstack(modalities)
        return np.asarray(states, dtype=np.float64), np.asarray(actions, dtype=np.float64)

    def to_state(self) -> dict[str, Any]:
        return {"params": {"state_fields": list(self.state_fields)}}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> IdentityProjection:
        return cls(**state["params"])

    def transform(self, rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
        return self.project(_state_rows(rollout, self.state_fields), rollout.action_emb)


class PCAProjection:
    """Principal components of the state and of the action embeddings, ``latent_dim`` each (at most)."""

    def __init__(self, latent_dim: int = 7, state_fields: Sequence[str] = ("state_emb",)) -> None:
        self.latent_dim = latent_dim
        self.state_fields = tuple(state_fields)

    def fit(self, rollouts: RolloutSet, *, seed: int = 0) -> Self:
        from sklearn.decomposition import PCA

        states = np.vstack([np.hstack(_state_rows(r, self.state_fields)) for r in rollouts])
        actions = np.vstack([np.asarray(r.action_emb, dtype=np.float64) for r in rollouts])
        for name, rows in (("state", states), ("action", actions)):
            pca = PCA(min(self.latent_dim, *rows.shape), svd_solver="full").fit(rows)
            setattr(self, f"{name}_mean_", pca.mean_)
            setattr(self, f"{name}_components_", pca.components_)
        return self

    def project(self, modalities: Sequence[np.ndarray], actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not hasattr(self, "state_mean_"):
            raise NotFittedError("PCAProjection is not fitted yet: call fit(train) first")
        states = np.hstack(modalities)
        actions = np.asarray(actions, dtype=np.float64)
        return (_snap((states - self.state_mean_) @ self.state_components_.T),
                _snap((actions - self.action_mean_) @ self.action_components_.T))

    def to_state(self) -> dict[str, Any]:
        return {"params": {"latent_dim": self.latent_dim, "state_fields": list(self.state_fields)},
                **{name: getattr(self, name).tolist() for name in
                   ("state_mean_", "state_components_", "action_mean_", "action_components_")}}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> PCAProjection:
        projection = cls(**state["params"])
        for name in ("state_mean_", "state_components_", "action_mean_", "action_components_"):
            setattr(projection, name, np.array(state[name], dtype=np.float64))
        return projection

    def transform(self, rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
        return self.project(_state_rows(rollout, self.state_fields), rollout.action_emb)


def _snap(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to float32 precision, as float64 (see the module notes)."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


class _MinMax:
    """Per-feature min-max scaling with training statistics (constant features map to 0)."""

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        self.low = np.asarray(low, dtype=np.float64)
        self.span = np.where(high > low, high - low, 1.0)

    @classmethod
    def from_state(cls, state: dict[str, list[float]]) -> _MinMax:
        """Inverse of :meth:`to_state`; exact where the state holds the span (``low + span − low`` can differ
        from ``span`` in its last bit; states saved before it was kept rebuild it from ``high``)."""
        scaler = cls(np.array(state["low"]), np.array(state["high"]))
        if "span" in state:
            scaler.span = np.array(state["span"], dtype=np.float64)
        return scaler

    @classmethod
    def fit(cls, rows: np.ndarray) -> _MinMax:
        return cls(rows.min(axis=0), rows.max(axis=0))

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        return (np.asarray(rows, dtype=np.float64) - self.low) / self.span

    def to_state(self) -> dict[str, list[float]]:
        return {"low": self.low.tolist(), "high": (self.low + self.span).tolist(), "span": self.span.tolist()}


def _build_modules(action_dim: int, modality_dims: Sequence[int], latent_dim: int, dropout: float) -> tuple[Any, Any]:
    from torch import nn

    class ActionVAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            hidden = 500
            self.encoder = nn.Sequential(nn.Linear(action_dim, hidden), nn.LeakyReLU(),
                                         nn.Linear(hidden, hidden), nn.LeakyReLU())
            self.mean = nn.Linear(hidden, latent_dim)
            self.log_var = nn.Linear(hidden, latent_dim)
            self.decoder = nn.Sequential(nn.Linear(latent_dim, hidden), nn.LeakyReLU(), nn.Linear(hidden, hidden),
                                         nn.LeakyReLU(), nn.Linear(hidden, action_dim), nn.Sigmoid())

        def encode(self, inputs):
            hidden = self.encoder(inputs[0])
            return self.mean(hidden), self.log_var(hidden)

        def decode(self, z):
            return [self.decoder(z)]

    class StateVAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            widths = [max(1, min(512, dim // 4)) for dim in modality_dims]
            self.branches = nn.ModuleList(
                nn.Sequential(nn.Linear(dim, width), nn.LayerNorm(width), nn.LeakyReLU(), nn.Dropout(dropout),
                              nn.Linear(width, 16)) for dim, width in zip(modality_dims, widths))
            fused = 16 * len(modality_dims)
            self.fuse = nn.Sequential(nn.Linear(fused, 64), nn.LayerNorm(64), nn.LeakyReLU())
            self.mean = nn.Linear(64, latent_dim)
            self.log_var = nn.Linear(64, latent_dim)
            self.unfuse = nn.Sequential(nn.Linear(latent_dim, 64), nn.LayerNorm(64), nn.LeakyReLU(),
                                        nn.Linear(64, fused))
            self.heads = nn.ModuleList(
                nn.Sequential(nn.Linear(16, width), nn.LayerNorm(width), nn.LeakyReLU(), nn.Dropout(dropout),
                              nn.Linear(width, dim), nn.Sigmoid()) for dim, width in zip(modality_dims, widths))

        def encode(self, inputs):
            import torch

            hidden = self.fuse(torch.cat([branch(x) for branch, x in zip(self.branches, inputs)], dim=1))
            return self.mean(hidden), self.log_var(hidden)

        def decode(self, z):
            parts = self.unfuse(z).split(16, dim=1)
            return [head(part) for head, part in zip(self.heads, parts)]

    return ActionVAE(), StateVAE()


class VAEProjection:
    """Per-policy VAEs for actions and states; the estimators see the posterior means.

    Parameters: ``latent_dim`` (d_z), ``state_fields`` (one state-VAE branch
    per field, e.g. ``("state_emb", "obs_state")``), ``epochs``,
    ``max_updates``, ``batch_size``, ``learning_rate`` (Adam), ``beta`` (KL
    weight) and ``dropout``. Learned: ``losses_`` (mean training loss per epoch for
    ``"action"`` and ``"state"``), the two modules and the scalers.

    Each VAE trains ``epochs`` passes over the training rows but at most
    ``max_updates`` optimiser steps (2,000 by default; ``None``: no cap). The
    paper gives no VAE budget; 30 passes suit a few thousand rows (a v1
    protocol's VAE takes at most about 1,800 steps, one source of 300 × 50
    rows, so the cap changes none of them) but at 300 rollouts × 400 steps
    they are 14,000 steps and a quarter of a whole tri-info fit. Measured in
    ``leaderboards/v1/floor-study/truncation.md`` (6× faster there; on the
    160-step PyBullet source no loss of AUC).
    """

    def __init__(self, latent_dim: int = 7, state_fields: Sequence[str] = ("state_emb",), epochs: int = 30,
                 batch_size: int = 256, learning_rate: float = 1e-3, beta: float = 0.01, dropout: float = 0.1,
                 max_updates: int | None = 2000) -> None:
        self.latent_dim = latent_dim
        self.state_fields = tuple(state_fields)
        self.epochs = epochs
        self.max_updates = max_updates
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.beta = beta
        self.dropout = dropout

    def get_params(self) -> dict[str, Any]:
        return {"latent_dim": self.latent_dim, "state_fields": list(self.state_fields), "epochs": self.epochs,
                "batch_size": self.batch_size, "learning_rate": self.learning_rate, "beta": self.beta,
                "dropout": self.dropout, "max_updates": self.max_updates}

    def fit(self, rollouts: RolloutSet, *, seed: int = 0) -> Self:
        import torch

        if len(rollouts) == 0:
            raise ValueError("cannot fit a VAE projection on an empty RolloutSet")
        modalities = [np.vstack(parts) for parts in zip(*(_state_rows(r, self.state_fields) for r in rollouts))]
        actions = np.vstack([np.asarray(r.action_emb, dtype=np.float64) for r in rollouts])
        self.action_scaler_ = _MinMax.fit(actions)
        self.state_scalers_ = [_MinMax.fit(rows) for rows in modalities]
        torch.manual_seed(seed)
        self.action_model_, self.state_model_ = _build_modules(
            actions.shape[1], [m.shape[1] for m in modalities], self.latent_dim, self.dropout)
        generator = torch.Generator().manual_seed(seed)
        self._compiled_encoders = None
        self.losses_ = {
            "action": self._train(self.action_model_, [self.action_scaler_(actions)], generator),
            "state": self._train(self.state_model_, [s(m) for s, m in zip(self.state_scalers_, modalities)],
                                 generator),
        }
        return self

    def updates_for(self, rows: int) -> int:
        """Optimiser steps each VAE takes on ``rows`` training rows: ``epochs`` passes, at most ``max_updates``."""
        passes = self.epochs * math.ceil(rows / self.batch_size)
        return passes if self.max_updates is None else min(passes, self.max_updates)

    def _train(self, model: Any, inputs: list[np.ndarray], generator: Any) -> list[float]:
        import torch

        tensors = [torch.as_tensor(x, dtype=torch.float32) for x in inputs]
        optimizer = torch.optim.Adam(model.parameters(), lr=self.learning_rate)
        rows = len(tensors[0])
        losses = []
        model.train()
        updates, budget = 0, self.updates_for(rows)
        while updates < budget:
            order = torch.randperm(rows, generator=generator)
            total, seen = 0.0, 0
            for start in range(0, rows, self.batch_size):
                if updates == budget:
                    break
                batch = [t[order[start:start + self.batch_size]] for t in tensors]
                mean, log_var = model.encode(batch)
                noise = torch.randn(mean.shape, generator=generator)
                z = mean + torch.exp(0.5 * log_var) * noise
                reconstruction = sum(((x_hat - x) ** 2).sum(dim=1) for x_hat, x in zip(model.decode(z), batch))
                kl = -0.5 * (1 + log_var - mean ** 2 - log_var.exp()).sum(dim=1)
                loss = (reconstruction + self.beta * kl).mean()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                updates += 1
                total += loss.item() * len(batch[0])
                seen += len(batch[0])
            losses.append(total / seen)
        model.eval()
        return losses

    def _encoders(self) -> tuple[Any, list[Any], Any]:
        """Compiled encoders (posterior mean only, :class:`harness.nets.SingleMLP`), built once from the modules
        with the min-max scaling of their inputs and the float32 rounding of their outputs inside: the action
        encoder, the state branches and the fusion; with one state modality, the branch and the fusion are one
        network (concatenating one branch is the identity), so a step makes two calls."""
        from harness.nets import SingleMLP

        if not hasattr(self, "action_model_"):
            raise NotFittedError("VAEProjection is not fitted yet: call fit(train) first")
        if getattr(self, "_compiled_encoders", None) is None:
            model = self.state_model_
            scalings = [(scaler.low, scaler.span) for scaler in self.state_scalers_]
            if len(model.branches) == 1:
                branches = [SingleMLP(model.branches[0], model.fuse, model.mean, min_max=scalings[0],
                                      round_outputs=True)]
                fuse = None
            else:
                branches = [SingleMLP(branch, min_max=scaling) for branch, scaling in zip(model.branches, scalings)]
                fuse = SingleMLP(model.fuse, model.mean, round_outputs=True)
            action_encoder = SingleMLP(self.action_model_.encoder, self.action_model_.mean,
                                       min_max=(self.action_scaler_.low, self.action_scaler_.span),
                                       round_outputs=True)
            self._compiled_encoders = (action_encoder, branches, fuse)
        return self._compiled_encoders

    def project(self, modalities: Sequence[np.ndarray], actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior means of states (one array per modality, rows = steps) and actions."""
        action_encoder, branches, fuse = self._encoders()
        encoded = [branch(rows) for branch, rows in zip(branches, modalities)]
        return (encoded[0] if fuse is None else fuse(np.hstack(encoded))), action_encoder(actions)

    def transform(self, rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
        return self.project(_state_rows(rollout, self.state_fields), rollout.action_emb)

    def to_state(self) -> dict[str, Any]:
        """Parameters, scalers and weights (torch tensors in a dict loadable with ``weights_only``)."""
        return {
            "params": self.get_params(),
            "action_dim": int(self.action_scaler_.low.shape[0]),
            "modality_dims": [int(s.low.shape[0]) for s in self.state_scalers_],
            "action_scaler": self.action_scaler_.to_state(),
            "state_scalers": [s.to_state() for s in self.state_scalers_],
            "action_model": self.action_model_.state_dict(),
            "state_model": self.state_model_.state_dict(),
            "losses": self.losses_,
        }

    @classmethod
    def from_state(cls, saved: dict[str, Any]) -> VAEProjection:
        """Inverse of :meth:`to_state`."""
        projection = cls(**saved["params"])
        projection.action_scaler_ = _MinMax.from_state(saved["action_scaler"])
        projection.state_scalers_ = [_MinMax.from_state(s) for s in saved["state_scalers"]]
        projection.action_model_, projection.state_model_ = _build_modules(
            saved["action_dim"], saved["modality_dims"], projection.latent_dim, projection.dropout)
        projection.action_model_.load_state_dict(saved["action_model"])
        projection.state_model_.load_state_dict(saved["state_model"])
        projection.action_model_.eval()
        projection.state_model_.eval()
        projection.losses_ = saved["losses"]
        projection._compiled_encoders = None
        return projection

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_state` to a torch file."""
        import torch

        torch.save(self.to_state(), path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> VAEProjection:
        """Inverse of :meth:`save`."""
        import torch

        return cls.from_state(torch.load(path, weights_only=True))


PROJECTIONS = {"vae": VAEProjection, "pca": PCAProjection, "none": IdentityProjection}


def projection_state(projection: Projection) -> dict[str, Any]:
    """``{"kind": ..., "state": ...}`` for any built-in projection (see :func:`projection_from_state`)."""
    kind = next(name for name, cls in PROJECTIONS.items() if isinstance(projection, cls))
    return {"kind": kind, "state": projection.to_state()}


def projection_from_state(saved: dict[str, Any]) -> Projection:
    return PROJECTIONS[saved["kind"]].from_state(saved["state"])


def make_projection(kind: str = "vae", **params: Any) -> Projection:
    """A new projection: ``"vae"`` (default), ``"pca"`` or ``"none"``, with its parameters."""
    if kind not in PROJECTIONS:
        raise ValueError(f"unknown projection {kind!r}; choose from {sorted(PROJECTIONS)}")
    if kind == "none":
        params.pop("latent_dim", None)
    return PROJECTIONS[kind](**params)
