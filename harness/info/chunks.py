"""Action-chunk scores of sampling policies: STAC's temporal consistency and FIPER's action-chunk entropy.

Convention (see :class:`~harness.data.Rollout`): ``sampled_chunks[t]`` holds
the N chunks (N, H, A) sampled at the policy call that produced step t's
action. Calls happen every h = ``exec_horizon`` steps (at t = 0, h, 2h, …),
so the record is constant within a call; sample 0 is the executed chunk.
Scores are computed once per call; :func:`per_step` spreads them back over
the steps.

* STAC (Sentinel): the biased MMD² with an RBF kernel between the overlapping
  parts of consecutive calls, prev[:, h:H] against curr[:, 0:H−h], each sample
  flattened to (H−h)·A' values (A' after dropping ignored dimensions):
  MMD² = mean K(X, X) + mean K(Y, Y) − 2 mean K(X, Y), diagonals included,
  k(a, b) = exp(−γ‖a − b‖²). ``gamma="median"`` sets γ = 1 / (2·median of the
  nonzero pooled squared distances), ``"inverse_dim"`` γ = 1/d, or a number.
  The first call scores 0.
* STAC-single (SAFE): d_c = mean_k ‖prev_exec[h + k] − curr_exec[k]‖₂ on the
  executed chunks, all dimensions; the first call scores 0.
* ACE (this project's reconstruction of FIPER's action-chunk entropy, not its
  exact formula): the mean over chunk positions of the Kozachenko–Leonenko
  entropy of the N samples at that position, k = min(5, N − 1); with fewer
  than 8 samples, the Gaussian entropy ½·log det(2πe(Σ + 10⁻⁶I)) of the
  regularised sample covariance instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from harness.data import NotApplicableError, RolloutSet
from harness.info.estimators import entropy_kl

CHUNK_SIGNALS = ("stac", "stac-single", "ace")
GAMMAS = ("median", "inverse_dim")
#: How to collect sampled chunks, named in every n/a reason that lacks them (a real flag and option).
GENERATIVE_HINT = "collect with a generative policy, e.g. --policy lerobot-diffusion:CKPT --option samples=N"
SAMPLES_HINT = f"it needs sampled_chunks (N per call): {GENERATIVE_HINT}"
#: Fewest samples per position for the k-NN entropy; below, ACE uses the Gaussian entropy.
KL_MIN_SAMPLES = 8


def call_steps(length: int, exec_horizon: int | None) -> np.ndarray:
    """The steps at which the policy was called."""
    return np.arange(0, length, exec_horizon or 1)


def per_step(per_call: np.ndarray, length: int, exec_horizon: int | None, *, hold: bool) -> np.ndarray:
    """Per-call values on the steps: held through each call (``hold``) or at the call's first step, 0 elsewhere."""
    h = exec_horizon or 1
    if hold:
        return np.repeat(per_call, h)[:length]
    out = np.zeros(length)
    out[call_steps(length, h)] = per_call
    return out


def rbf_gamma(x: np.ndarray, y: np.ndarray, gamma: str | float) -> float:
    """The RBF γ for samples ``x`` and ``y`` (rows): the median heuristic, 1/d or a fixed value."""
    if gamma == "inverse_dim":
        return 1.0 / x.shape[1]
    if gamma == "median":
        pooled = np.vstack([x, y])
        squared = _squared_distances(pooled, pooled)
        nonzero = squared[squared > 0]
        return 1.0 / (2.0 * float(np.median(nonzero))) if len(nonzero) else 1.0
    if isinstance(gamma, str):
        raise ValueError(f"gamma must be one of {GAMMAS} or a positive number, got {gamma!r}")
    if gamma <= 0:
        raise ValueError(f"gamma must be positive, got {gamma}")
    return float(gamma)


def mmd_rbf(x: np.ndarray, y: np.ndarray, gamma: str | float = "median") -> float:
    """Biased (V-statistic) MMD² between the rows of ``x`` and ``y`` under an RBF kernel."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    g = rbf_gamma(x, y, gamma)
    return float(np.exp(-g * _squared_distances(x, x)).mean() + np.exp(-g * _squared_distances(y, y)).mean()
                 - 2.0 * np.exp(-g * _squared_distances(x, y)).mean())


def _squared_distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.sum((x[:, None, :] - y[None, :, :]) ** 2, axis=-1)


def overlap_start(horizon: int, exec_horizon: int | None) -> int:
    """h, after checking that consecutive chunks of length ``horizon`` overlap."""
    h = exec_horizon or 1
    if horizon - h <= 0:
        raise ValueError(f"chunks of horizon H={horizon} executed {h} steps at a time do not overlap "
                         f"(STAC needs H > exec_horizon)")
    return h


def stac_mmd(calls: np.ndarray, exec_horizon: int | None, gamma: str | float = "median",
             drop_dims: Sequence[int] = ()) -> np.ndarray:
    """STAC's MMD² per call, from the sampled chunks at the calls (C, N, H, A)."""
    calls = np.asarray(calls, dtype=np.float64)
    h = overlap_start(calls.shape[2], exec_horizon)
    keep = np.setdiff1d(np.arange(calls.shape[3]), np.arange(calls.shape[3])[list(drop_dims)])
    calls = calls[..., keep]
    out = np.zeros(len(calls))
    for c in range(1, len(calls)):
        prev = calls[c - 1][:, h:].reshape(calls.shape[1], -1)
        curr = calls[c][:, :calls.shape[2] - h].reshape(calls.shape[1], -1)
        out[c] = mmd_rbf(prev, curr, gamma)
    return out


def stac_single(calls: np.ndarray, exec_horizon: int | None) -> np.ndarray:
    """SAFE's single-sample STAC per call, from the executed chunks (sample 0) of the calls (C, N, H, A)."""
    executed = np.asarray(calls, dtype=np.float64)[:, 0]
    h = overlap_start(executed.shape[1], exec_horizon)
    out = np.zeros(len(executed))
    if len(executed) > 1:
        gaps = executed[:-1, h:] - executed[1:, :executed.shape[1] - h]
        out[1:] = np.linalg.norm(gaps, axis=-1).mean(axis=1)
    return out


def action_chunk_entropy(samples: np.ndarray) -> float:
    """ACE of one call's N sampled chunks (N, H, A): the mean per-position entropy, in nats."""
    samples = np.asarray(samples, dtype=np.float64)
    n = len(samples)
    if n < 2:
        raise ValueError(f"the action-chunk entropy needs at least 2 sampled chunks per call, got {n}")
    if n >= KL_MIN_SAMPLES:
        k = min(5, n - 1)
        return float(np.mean([entropy_kl(samples[:, position], k) for position in range(samples.shape[1])]))
    return float(np.mean([_gaussian_entropy(samples[:, position]) for position in range(samples.shape[1])]))


def _gaussian_entropy(x: np.ndarray) -> float:
    covariance = np.atleast_2d(np.cov(x, rowvar=False)) + 1e-6 * np.eye(x.shape[1])
    return 0.5 * float(np.linalg.slogdet(2 * np.pi * np.e * covariance)[1])


def ace(calls: np.ndarray) -> np.ndarray:
    """ACE per call, from the sampled chunks at the calls (C, N, H, A)."""
    return np.array([action_chunk_entropy(samples) for samples in calls])


def chunk_scores(signal: str, calls: np.ndarray, exec_horizon: int | None, gamma: str | float = "median",
                 drop_dims: Sequence[int] = ()) -> np.ndarray:
    """Per-call values of chunk score ``signal`` from the sampled chunks at the calls (C, N, H, A)."""
    if signal == "ace":
        return ace(calls)
    if signal == "stac-single":
        return stac_single(calls, exec_horizon)
    return stac_mmd(calls, exec_horizon, gamma, drop_dims)


def calls_of(rollout: Any) -> np.ndarray:
    """The sampled chunks at a rollout's policy calls (C, N, H, A)."""
    return rollout.sampled_chunks[call_steps(rollout.length, rollout.exec_horizon)]


class ChunkStream:
    """Streams a per-call chunk score: at each call's first step, scores it from its chunks and the previous call's."""

    def __init__(self, per_call: Any, exec_horizon: int | None) -> None:
        self._per_call = per_call
        self._h = exec_horizon or 1
        self.reset()

    def reset(self) -> None:
        self._t = 0
        self._previous: np.ndarray | None = None
        self._value = np.nan

    def update(self, sampled_chunks: np.ndarray | None) -> tuple[float, bool]:
        """The current call's value, and whether this step started a new call."""
        new_call = self._t % self._h == 0
        if new_call:
            current = np.asarray(sampled_chunks, dtype=np.float64)
            calls = np.stack([current] if self._previous is None else [self._previous, current])
            self._value = float(self._per_call(calls, self._h)[-1])
            self._previous = current
        self._t += 1
        return self._value, new_call


def check_chunk_signal(signal: str) -> None:
    if signal not in CHUNK_SIGNALS:
        raise ValueError(f"signal must be one of {CHUNK_SIGNALS}, got {signal!r}")


def check_chunk_rollouts(rollouts: RolloutSet, signal: str) -> None:
    """Refuse rollouts a chunk score cannot be computed on, with the reason (recorded as n/a)."""
    check_samples(rollouts, signal, minimum=1 if signal == "stac-single" else 2)
    if signal != "ace":
        check_overlap(rollouts, signal)


def check_samples(rollouts: RolloutSet, name: str, *, minimum: int) -> None:
    """Refuse sampled chunks with fewer than ``minimum`` samples per call (a deterministic policy records 1)."""
    n_samples = rollouts.shape("sampled_chunks")[0]
    if n_samples < minimum:
        raise NotApplicableError(f"n/a: {name} needs at least {minimum} sampled chunks per call, these rollouts have "
                                 f"{n_samples} (a deterministic policy); {GENERATIVE_HINT}")


def check_overlap(rollouts: RolloutSet, name: str) -> None:
    """Refuse chunks that consecutive calls do not overlap on (horizon H ≤ exec_horizon)."""
    horizon = rollouts.shape("sampled_chunks")[1]
    for info in rollouts.infos:
        if horizon <= (info.exec_horizon or 1):
            raise NotApplicableError(f"n/a: episode {info.episode_id!r}: {name} compares consecutive chunks on their "
                                     f"overlap, but chunks of horizon {horizon} executed {info.exec_horizon or 1} "
                                     f"steps per call do not overlap")
