"""Scalar-score baselines in the shared GRU pipeline: the action-continuity scores, GRU-STAC and FIPER-ACE.

Registered ids: ``var``, ``knn``, ``cos``, ``grad`` (:class:`ActionScoreDetector`
on the action embeddings, over Tri-Info's window) and ``gru-stac``,
``fiper-ace`` (:class:`ChunkScoreDetector` on the sampled chunks). Each feeds
its one signal to a GRU, exactly as Tri-Info feeds each of its metrics, so a
comparison differs only in the signal. Definitions: :mod:`harness.info.actions`
and :mod:`harness.info.chunks`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from harness.contracts import StepRecord
from harness.data import RolloutSet
from harness.detect.fixed_signals import FixedSignalDetector
from harness.info import chunks
from harness.info.actions import (
    ACTION_SCORES,
    action_score_function,
    first_action_score_step,
    windowed_action_score,
)
from harness.info.windows import check_warmup
from harness.info.chunks import (
    SAMPLES_HINT,
    ChunkStream,
    calls_of,
    check_chunk_rollouts,
    check_chunk_signal,
    chunk_scores,
)


class ActionScoreDetector(FixedSignalDetector):
    """One action-continuity score (``signal``: var, knn, cos or grad) over a window of ``window`` steps.

    ``k`` is the neighbour count of ``knn``; ``warmup`` as for Tri-Info (``"full"``: scored from the first
    full window, t = W − 1). Scaling and GRU parameters as in :class:`~plugins.detectors.info.TriInfoDetector`,
    except that the GRUs keep torch's initialisation of the update gate (``memory_horizon=None``).
    """

    requires = ("action_emb",)

    def __init__(self, signal: str = "var", window: int = 30, k: int = 5, warmup: str = "full",
                 scaling: str = "robust", clip: float | None = 5.0, hidden_size: int = 256, epochs: int = 50,
                 batch_size: int = 16, learning_rate: float = 1e-3, weight_decay: float = 1e-4, dropout: float = 0.1,
                 validation_fraction: float = 0.0, patience: int = 10, min_updates: int = 0, truncation: int | None = None,
                 memory_horizon: int | None = None, input_init: str = "torch",
                 fuse: Sequence[str] | None = None, diagnosis_threshold: float = 2.0) -> None:
        self._set_params(locals())
        _, minimum = action_score_function(signal, k)
        if window < minimum:
            raise ValueError(f"{signal} needs a window of at least {minimum} steps, got {window}")
        check_warmup(warmup)

    @property
    def signal_names(self) -> tuple[str, ...]:
        return (self.signal,)

    def _signals(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return [windowed_action_score(self.signal, r.action_emb, self.window, self.k, self.warmup)[:, None]
                for r in rollouts]

    def _signal_stream(self, source: str | None) -> Any:
        self.monitored_exec_horizon(source)  # validates the source
        return _ActionScoreStream(self.signal, self.window, self.k, self.warmup)


class _ActionScoreStream:
    def __init__(self, signal: str, window: int, k: int, warmup: str) -> None:
        self._score, _ = action_score_function(signal, k)
        self._first = first_action_score_step(signal, window, k, warmup)
        self._window: deque[np.ndarray] = deque(maxlen=window)
        self._count = 0

    def reset(self) -> None:
        self._window.clear()
        self._count = 0

    def update(self, record: StepRecord, extra: dict[str, np.ndarray]) -> np.ndarray:
        self._window.append(np.asarray(record.action_emb, dtype=np.float64))
        self._count += 1
        if self._count <= self._first:
            return np.array([np.nan])
        return np.array([self._score(np.stack(self._window))])


class ChunkScoreDetector(FixedSignalDetector):
    """A per-call chunk score held over the call's steps: ``signal="stac"`` (MMD², GRU-STAC), ``"stac-single"``
    or ``"ace"`` (FIPER-ACE).

    STAC options: ``gamma`` (``"median"``, ``"inverse_dim"`` or a number) and
    ``drop_gripper`` (leave ``gripper_dims`` out of the distance).
    """

    requires = ("sampled_chunks",)
    field_hints: ClassVar[dict[str, str]] = {"sampled_chunks": SAMPLES_HINT}

    def __init__(self, signal: str = "stac", gamma: str | float = "median", drop_gripper: bool = False,
                 gripper_dims: Sequence[int] = (-1,), scaling: str = "robust", clip: float | None = 5.0,
                 hidden_size: int = 256, epochs: int = 50, batch_size: int = 16, learning_rate: float = 1e-3,
                 weight_decay: float = 1e-4, dropout: float = 0.1, validation_fraction: float = 0.0,
                 patience: int = 10, min_updates: int = 0, truncation: int | None = None,
                 memory_horizon: int | None = None, input_init: str = "torch", fuse: Sequence[str] | None = None,
                 diagnosis_threshold: float = 2.0) -> None:
        self._set_params(locals())
        check_chunk_signal(signal)

    @property
    def signal_names(self) -> tuple[str, ...]:
        return (self.signal,)

    def _check_rollouts(self, rollouts: RolloutSet) -> None:
        super()._check_rollouts(rollouts)
        check_chunk_rollouts(rollouts, self.signal)

    def _per_call(self, calls: np.ndarray, exec_horizon: int | None) -> np.ndarray:
        return chunk_scores(self.signal, calls, exec_horizon, self.gamma,
                            self.gripper_dims if self.drop_gripper else ())

    def _signals(self, rollouts: RolloutSet) -> list[np.ndarray]:
        out = []
        for rollout in rollouts:
            values = self._per_call(calls_of(rollout), rollout.exec_horizon)
            out.append(chunks.per_step(values, rollout.length, rollout.exec_horizon, hold=True)[:, None])
        return out

    def _signal_stream(self, source: str | None) -> Any:
        return _HeldChunkScore(ChunkStream(self._per_call, self.monitored_exec_horizon(source)))


class _HeldChunkScore:
    def __init__(self, stream: ChunkStream) -> None:
        self._stream = stream

    def reset(self) -> None:
        self._stream.reset()

    def update(self, record: StepRecord, extra: dict[str, np.ndarray]) -> np.ndarray:
        return np.array([self._stream.update(record.sampled_chunks)[0]])


__all__ = ["ACTION_SCORES", "ActionScoreDetector", "ChunkScoreDetector"]
