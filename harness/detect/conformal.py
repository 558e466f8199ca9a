"""FunctionalCP: a time-varying alarm threshold θ(t), calibrated on successful calibration rollouts.

Scores are interpolated onto a normalised time grid over [0, 1] (step t of a
rollout of T steps sits at t / (T − 1)). The grid holds ``grid_size`` evenly
spaced points and every calibration rollout's own step times, so θ is exact
(not interpolated twice) at the steps of rollouts as long as a calibration
one: on a rising score curve, interpolating the curves onto an even grid and
θ back from it would put θ just below the very scores it was calibrated on.
Two variants:

* ``"pointwise"`` (the paper's): θ(g) is the finite-sample-corrected (1 − α)
  quantile at each grid point, the ⌈(n + 1)(1 − α)⌉-th smallest of the n
  calibration scores there. It bounds the chance that a new success exceeds
  θ *at a given time* by α; it does **not** bound the chance that a success
  alarms *somewhere* along its trajectory, which is usually larger (the
  paper's own TNR of 0.87 at α = 0.05).
* ``"band"`` (SAFE / FAIL-Detect, Diquigiovanni et al.): a one-sided band
  μ(t) + h·σ(t). A seeded ``band_train_fraction`` of the successes gives the
  mean μ and the "Tfunc" modulation σ; on the rest, each curve's
  nonconformity is R = max_t (s(t) − μ(t)) / σ(t), and h is the
  finite-sample index R_(⌈(n₂ + 1)(1 − α)⌉). The guarantee is over the whole
  curve: a new success alarms anywhere with probability ≤ α.

A rollout alarms at the first step whose score is strictly above θ, by more
than a relative 1e-9 (:data:`TIE_TOLERANCE`). During the warm-up every rollout
has the same score, so θ equals it exactly there; the tolerance keeps
rounding differences between offline and online evaluation from turning that
tie into an alarm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Self

import numpy as np

from harness.errors import NotFittedError

METHODS = ("pointwise", "band")
TIE_TOLERANCE = 1e-9


class CalibrationSizeError(ValueError):
    """Too few calibration successes for the finite-sample quantile at this α (the message states the minimum)."""


def progress_of(length: int) -> np.ndarray:
    """Normalised time of each step of a rollout of ``length`` steps."""
    return np.linspace(0.0, 1.0, length) if length > 1 else np.zeros(1)


def conformal_rank(n: int, alpha: float) -> int:
    """⌈(n + 1)(1 − α)⌉, the finite-sample quantile index (1-based)."""
    return math.ceil((n + 1) * (1 - alpha) - 1e-9)


def minimum_calibration_size(alpha: float) -> int:
    """The smallest n for which the finite-sample quantile exists (rank ≤ n)."""
    n = 1
    while conformal_rank(n, alpha) > n:
        n += 1
    return n


class FunctionalCP:
    """Time-varying threshold from successful calibration score curves.

    Learned: ``grid_`` (G ≥ ``grid_size`` points over [0, 1]), ``threshold_`` (θ on the grid)
    and, for the band, ``mean_``, ``modulation_`` and ``width_``.
    """

    def __init__(self, alpha: float = 0.1, method: str = "pointwise", grid_size: int = 100,
                 band_train_fraction: float = 0.3, seed: int = 0) -> None:
        if not 0 < alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if grid_size < 100:
            raise ValueError(f"grid_size must be at least 100, got {grid_size}")
        self.alpha = alpha
        self.method = method
        self.grid_size = grid_size
        self.band_train_fraction = band_train_fraction
        self.seed = seed

    def fit(self, success_scores: Sequence[np.ndarray]) -> Self:
        """Calibrate on the per-step scores of successful calibration rollouts."""
        self.grid_ = np.unique(np.concatenate([np.linspace(0.0, 1.0, self.grid_size),
                                               *(progress_of(len(s)) for s in success_scores)]))
        curves = np.stack([np.interp(self.grid_, progress_of(len(s)), np.asarray(s, dtype=np.float64))
                           for s in success_scores]) if len(success_scores) else np.empty((0, self.grid_size))
        if self.method == "pointwise":
            self._fit_pointwise(curves)
        else:
            self._fit_band(curves)
        return self

    def _fit_pointwise(self, curves: np.ndarray) -> None:
        n = len(curves)
        rank = conformal_rank(n, self.alpha)
        if rank > n:
            raise CalibrationSizeError(f"FunctionalCP(alpha={self.alpha}) needs at least "
                                       f"{minimum_calibration_size(self.alpha)} successful calibration rollouts; "
                                       f"got {n}")
        self.threshold_ = np.sort(curves, axis=0)[rank - 1]

    def _fit_band(self, curves: np.ndarray) -> None:
        n = len(curves)
        n_train = max(1, int(round(self.band_train_fraction * n)))
        n_cal = n - n_train
        needed = minimum_calibration_size(self.alpha)
        if n_cal < needed:
            raise CalibrationSizeError(
                f"FunctionalCP(alpha={self.alpha}, method='band') needs at least {needed} calibration curves after "
                f"the {self.band_train_fraction:.0%} modulation split, i.e. "
                f"{needed + max(1, math.ceil(self.band_train_fraction * needed))} successes; got {n}")
        order = np.random.default_rng(self.seed).permutation(n)
        train, cal = curves[order[:n_train]], curves[order[n_train:]]
        self.mean_ = train.mean(axis=0)
        deviations = np.abs(train - self.mean_)
        rank = conformal_rank(n_train, self.alpha)
        if rank > n_train:
            self.modulation_ = deviations.max(axis=0) + 1e-8
        else:
            gamma = np.sort(deviations.max(axis=1))[rank - 1]
            self.modulation_ = deviations[deviations.max(axis=1) <= gamma].max(axis=0) + 1e-8
        nonconformity = np.max((cal - self.mean_) / self.modulation_, axis=1)
        self.width_ = float(np.sort(nonconformity)[conformal_rank(n_cal, self.alpha) - 1])
        self.threshold_ = self.mean_ + self.width_ * self.modulation_

    def to_state(self) -> dict[str, object]:
        learned = {name: np.asarray(getattr(self, name)).tolist() for name in
                   ("grid_", "threshold_", "mean_", "modulation_", "width_") if hasattr(self, name)}
        return {"params": {"alpha": self.alpha, "method": self.method, "grid_size": self.grid_size,
                           "band_train_fraction": self.band_train_fraction, "seed": self.seed}, "learned": learned}

    @classmethod
    def from_state(cls, state: dict) -> FunctionalCP:
        cp = cls(**state["params"])
        for name, value in state["learned"].items():
            setattr(cp, name, np.array(value) if isinstance(value, list) else value)
        return cp

    def threshold(self, progress: np.ndarray | float) -> np.ndarray:
        """θ at normalised time(s) ``progress`` (linear interpolation on the grid)."""
        if not hasattr(self, "threshold_"):
            raise NotFittedError("FunctionalCP is not fitted yet: call fit(calibration success scores) first")
        return np.interp(progress, self.grid_, self.threshold_)

    def exceeds(self, scores: np.ndarray | float, progress: np.ndarray | float) -> np.ndarray | bool:
        """Whether ``scores`` at normalised times ``progress`` are above θ (beyond the tie tolerance)."""
        threshold = self.threshold(progress)
        return np.asarray(scores) > threshold + TIE_TOLERANCE * np.maximum(1.0, np.abs(threshold))

    def alarm_step(self, scores: np.ndarray) -> int | None:
        """The first step whose score is above θ, or None."""
        scores = np.asarray(scores, dtype=np.float64)
        above = np.flatnonzero(self.exceeds(scores, progress_of(len(scores))))
        return int(above[0]) if len(above) else None

    def alarm_progress(self, scores: Sequence[np.ndarray]) -> np.ndarray:
        """Normalised time of each rollout's first alarm; NaN where it never alarms."""
        out = np.full(len(scores), np.nan)
        for index, curve in enumerate(scores):
            step = self.alarm_step(curve)
            if step is not None:
                out[index] = progress_of(len(curve))[step]
        return out
