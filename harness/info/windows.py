"""Windowed information metrics along a trajectory, in batch and streaming form, with identical numbers.

At step t (0-based) the window holds the pairs (s_i, a_i) for
i = max(0, t − W + 1) .. t. Once t ≥ W − 1 this is the paper's sliding window
of W pairs, and only there are the metrics defined as the paper defines them.

Warm-up (``warmup``):

* ``"full"`` (default, the paper's definition): rows t < W − 1 are NaN, "no
  opinion yet"; the first scored step is t = W − 1.
* ``"grow"`` (outside the paper, kept for comparison): before the first full
  window the window grows from step 0, and a metric is reported from the
  first step whose window holds k + 2 pairs (so that next-step metrics have
  k + 1 samples), i.e. from t = k + 1. Those early values have a bias that
  depends on the window size (next-step MI often exactly 0), the same for
  successes and failures, which is why it is off by default.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harness.info import kernels
from harness.info.estimators import as_samples
from harness.info.metrics import METRICS, kernel_plan


WARMUPS = ("full", "grow")


def check_warmup(warmup: str) -> str:
    """Validate a warm-up rule (see the module notes)."""
    if warmup not in WARMUPS:
        raise ValueError(f"warmup must be one of {WARMUPS}, got {warmup!r}")
    return warmup


def first_metric_step(window: int, k: int, warmup: str = "full") -> int:
    """The first step whose metrics are reported under ``warmup``."""
    return window - 1 if check_warmup(warmup) == "full" else k + 1


def apply_warmup(values: np.ndarray, window: int, k: int, warmup: str = "full") -> np.ndarray:
    """Metric rows (T, m) computed with a growing window, with the rows ``warmup`` does not score set to NaN."""
    out = np.array(values, dtype=np.float64, copy=True)
    out[:first_metric_step(window, k, warmup)] = np.nan
    return out


def check_window(window: int, k: int) -> tuple[int, int]:
    """Validate the window size and neighbour count together."""
    for name, value in (("window", window), ("k", k)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if k > window - 2:
        raise ValueError(f"k={k} is too large for window={window}: next-step metrics use window - 1 samples and "
                         f"need k + 1 of them, so k must be at most window - 2 = {window - 2}")
    return int(window), int(k)


class _Kernel:
    """The constant inputs of the compiled kernels for one (window, k, metrics, dims) request."""

    def __init__(self, window: int, k: int, metrics: Sequence[str], state_dim: int, action_dim: int) -> None:
        self.window, self.k = check_window(window, k)
        self.plan = kernel_plan(metrics)
        self.metrics = tuple(metrics)
        self.dims = (state_dim, action_dim)
        self.entropy_dims = np.array(self.dims, dtype=np.int64)[self.plan.entropy_variable]
        self.psi = kernels.digamma_table(self.window + 1)
        self.pattern_s = kernels.jitter_table(self.window, state_dim, 0)
        self.pattern_a = kernels.jitter_table(self.window, action_dim, 1)

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        out = np.empty((len(states), len(self.metrics)))
        p = self.plan
        kernels.rollout_metrics(states, actions, self.window, self.k, p.kinds, p.space_parts, p.x_space, p.y_space,
                                p.next_step, self.entropy_dims, self.psi, self.pattern_s, self.pattern_a, out)
        return out

    def stream_step(self, states: np.ndarray, actions: np.ndarray, bands: np.ndarray, count: int,
                    state: np.ndarray, action: np.ndarray, out: np.ndarray) -> bool:
        p = self.plan
        return kernels.stream_step(states, actions, bands[0], bands[1], count, state, action, self.k, p.kinds,
                                   p.space_parts, p.x_space, p.y_space, p.next_step, self.entropy_dims, self.psi,
                                   self.pattern_s, self.pattern_a, out)


def _paired(state_emb: np.ndarray, action_emb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    states, actions = as_samples(state_emb, "state_emb"), as_samples(action_emb, "action_emb")
    if len(states) != len(actions):
        raise ValueError(f"state_emb has {len(states)} steps but action_emb has {len(actions)}")
    return states, actions


def windowed_metrics(state_emb: np.ndarray, action_emb: np.ndarray, window: int = 30, k: int = 5,
                     metrics: Sequence[str] = METRICS, warmup: str = "full") -> np.ndarray:
    """The metrics at every step of one trajectory: an array (T, len(metrics)), NaN during warm-up.

    One compiled call covers all windows; there is no Python loop per window.
    """
    check_warmup(warmup)
    states, actions = _paired(state_emb, action_emb)
    grown = _Kernel(window, k, metrics, states.shape[1], actions.shape[1]).rollout(states, actions)
    return apply_warmup(grown, window, k, warmup)


class WindowedMetrics:
    """Streaming counterpart of :func:`windowed_metrics`: ``update(s_t, a_t)`` returns the row for step t.

    Keeps the last ``window`` pairs and their max-norm distance bands; each
    update computes the new pair's distances to the others and one window's
    estimate, and equals the batch result at the same step bit for bit (the
    distances and sums are the same operations in the same order).
    """

    def __init__(self, window: int = 30, k: int = 5, metrics: Sequence[str] = METRICS, warmup: str = "full") -> None:
        self.window, self.k = check_window(window, k)
        self.warmup = check_warmup(warmup)
        self.metrics = tuple(metrics)
        kernel_plan(self.metrics)
        self._kernel: _Kernel | None = None
        self._first_scored = first_metric_step(self.window, self.k, self.warmup)
        self.reset()

    def reset(self) -> None:
        """Start a new trajectory."""
        self._count = 0
        self._states: np.ndarray | None = None
        self._actions: np.ndarray | None = None

    def update(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Add the pair for the next step and return that step's metrics (NaN during warm-up)."""
        state = np.asarray(state, dtype=np.float64).ravel()
        action = np.asarray(action, dtype=np.float64).ravel()
        if self._states is None:
            self._start(state.shape[0], action.shape[0])
        elif state.shape[0] != self._states.shape[1] or action.shape[0] != self._actions.shape[1]:
            raise ValueError(f"step {self._count}: state/action dims {state.shape[0]}/{action.shape[0]} differ from "
                             f"the trajectory's {self._states.shape[1]}/{self._actions.shape[1]}")
        out = np.empty(len(self.metrics))
        if not self._kernel.stream_step(self._states, self._actions, self._bands, self._count, state, action,
                                        out):
            raise ValueError(f"step {self._count}: non-finite value (NaN or Inf) in the state or action")
        if self._count < self._first_scored:
            out[:] = np.nan
        self._count += 1
        return out

    def _start(self, state_dim: int, action_dim: int) -> None:
        if state_dim == 0 or action_dim == 0:
            raise ValueError("state and action must each have at least one feature")
        if self._kernel is None or self._kernel.dims != (state_dim, action_dim):
            self._kernel = _Kernel(self.window, self.k, self.metrics, state_dim, action_dim)
        self._states = np.empty((self.window, state_dim))
        self._actions = np.empty((self.window, action_dim))
        self._bands = np.empty((2, self.window, self.window))
