"""FunctionalCP: a time-varying alarm threshold θ(t), calibrated on successful calibration rollouts.

Scores are interpolated onto a normalised time grid over [0, 1] (step t of a
rollout of T steps sits at t / (T − 1)). The grid holds ``grid_size`` evenly
spaced points and every calibration rollout's own step times, so θ is exact
(not interpolated twice) at the steps of rollouts as long as a calibration
one: on a rising score curve, interpolating the curves onto an even grid and
θ back from it would put θ just below the very scores it was calibrated on.
Steps a detector leaves NaN (no opinion yet, e.g. before its first full
window) never alarm and take no part in the fit: a grid point next to an
unscored step is NaN on that curve (``np.interp`` propagates NaN), and θ
at a grid point is fitted from the curves that are scored there. Where no
curve is scored, θ is carried from the nearest grid point where it is known.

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
  curve: a new success alarms anywhere with probability ≤ α. σ(t) has a
  floor, ``modulation_floor`` × the pooled standard deviation of the
  modulation curves' scores: where the successes agree to the last digit
  (a constant stretch of score), an unfloored σ of ~1e-8 would turn a
  rounding difference into an alarm, or inflate h for the whole curve.
  The harness's headline rule (SAFE's and FAIL-Detect's choice).

A rollout alarms at the first step whose score is strictly above θ, by more
than a relative 1e-9 (:data:`TIE_TOLERANCE`). During the warm-up every rollout
has the same score, so θ equals it exactly there; the tolerance keeps
rounding differences between offline and online evaluation from turning that
tie into an alarm.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Self

import numpy as np

from harness.errors import FailbenchError, NotFittedError

METHODS = ("pointwise", "band")
TIE_TOLERANCE = 1e-9


class CalibrationSizeError(FailbenchError, ValueError):
    """Too few calibration successes for the finite-sample quantile at this α (the message states the minimum)."""


def progress_of(length: int) -> np.ndarray:
    """Normalised time of each step of a rollout of ``length`` steps."""
    return np.linspace(0.0, 1.0, length) if length > 1 else np.zeros(1)


def conformal_rank(n: int, alpha: float) -> int:
    """⌈(n + 1)(1 − α)⌉, the finite-sample quantile index (1-based)."""
    return math.ceil((n + 1) * (1 - alpha) - 1e-9)


def minimum_band_size(alpha: float, train_fraction: float = 0.3) -> int:
    """The fewest successes for which the band's split leaves enough calibration curves at ``alpha``."""
    needed, n = minimum_calibration_size(alpha), 2
    while n - max(1, int(round(train_fraction * n))) < needed:
        n += 1
    return n


def minimum_size(alpha: float, method: str = "band") -> int:
    """The fewest successes :class:`FunctionalCP` needs at ``alpha`` with ``method`` (default fractions)."""
    return minimum_band_size(alpha) if method == "band" else minimum_calibration_size(alpha)


def fill_gaps(grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` on ``grid`` with NaN points filled from the nearest known points (linear inside, constant out)."""
    known = np.isfinite(values)
    if known.all() or not known.any():
        return values
    return np.interp(grid, grid[known], values[known])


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

    def __init__(self, alpha: float = 0.1, method: str = "band", grid_size: int = 100,
                 band_train_fraction: float = 0.3, modulation_floor: float = 0.05, seed: int = 0) -> None:
        if not 0 < alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if grid_size < 100:
            raise ValueError(f"grid_size must be at least 100, got {grid_size}")
        self.alpha = alpha
        self.method = method
        self.grid_size = grid_size
        if not 0 < band_train_fraction < 1:
            raise ValueError(f"band_train_fraction must be in (0, 1), got {band_train_fraction}")
        if modulation_floor < 0:
            raise ValueError(f"modulation_floor must be non-negative, got {modulation_floor}")
        self.band_train_fraction = band_train_fraction
        self.modulation_floor = modulation_floor
        self.seed = seed

    def fit(self, success_scores: Sequence[np.ndarray]) -> Self:
        """Calibrate on the per-step scores of successful calibration rollouts (NaN steps unscored)."""
        success_scores = [np.asarray(s, dtype=np.float64) for s in success_scores]
        self.grid_ = np.unique(np.concatenate([np.linspace(0.0, 1.0, self.grid_size),
                                               *(progress_of(len(s)) for s in success_scores)]))
        curves = np.stack([np.interp(self.grid_, progress_of(len(s)), s) for s in success_scores]) \
            if success_scores else np.empty((0, len(self.grid_)))
        scored = np.isfinite(curves).any(axis=1)
        curves = curves[scored]  # a success with no scored step says nothing
        self.unscored_successes_ = int((~scored).sum())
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
                                       f"{minimum_calibration_size(self.alpha)} successful calibration rollouts "
                                       f"with a scored step; got {n}{self._unscored_note()}")
        scored = np.isfinite(curves).sum(axis=0)
        ranks = np.array([conformal_rank(m, self.alpha) for m in range(n + 1)])[scored]
        ordered = np.sort(curves, axis=0)  # NaN sorts last, so the first `scored` rows are the scored values
        threshold = np.full(len(self.grid_), np.nan)
        known = ranks <= scored
        threshold[known] = ordered[ranks[known] - 1, np.flatnonzero(known)]
        self.threshold_ = fill_gaps(self.grid_, threshold)

    def _fit_band(self, curves: np.ndarray) -> None:
        n = len(curves)
        n_train = max(1, int(round(self.band_train_fraction * n)))
        n_cal = n - n_train
        needed = minimum_calibration_size(self.alpha)
        if n_cal < needed:
            raise CalibrationSizeError(
                f"FunctionalCP(alpha={self.alpha}, method='band') needs at least {needed} calibration curves after "
                f"the {self.band_train_fraction:.0%} modulation split, i.e. "
                f"{minimum_band_size(self.alpha, self.band_train_fraction)} successes with a scored step; got {n}"
                f"{self._unscored_note()}")
        order = np.random.default_rng(self.seed).permutation(n)
        train, cal = curves[order[:n_train]], curves[order[n_train:]]
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN grid points stay NaN, then are carried
            mean = fill_gaps(self.grid_, np.nanmean(train, axis=0))
            deviations = np.abs(train - mean)
            largest = np.nanmax(deviations, axis=1)
            rank = conformal_rank(n_train, self.alpha)
            typical = deviations if rank > n_train else deviations[largest <= np.sort(largest)[rank - 1]]
            modulation = fill_gaps(self.grid_, np.nanmax(typical, axis=0))
        spread = float(np.nanstd(train)) if np.isfinite(train).any() else 0.0
        floor = max(self.modulation_floor * spread, 1e-8)
        self.mean_ = mean
        self.modulation_ = np.maximum(np.nan_to_num(modulation, nan=floor), floor)
        nonconformity = np.nanmax((cal - self.mean_) / self.modulation_, axis=1)
        self.width_ = float(np.sort(nonconformity)[conformal_rank(n_cal, self.alpha) - 1])
        self.threshold_ = self.mean_ + self.width_ * self.modulation_

    def _unscored_note(self) -> str:
        if not self.unscored_successes_:
            return ""
        return (f" ({self.unscored_successes_} more have no scored step: they end before the detector's first "
                f"scored step)")

    def to_state(self) -> dict[str, object]:
        learned = {name: np.asarray(getattr(self, name)).tolist() for name in
                   ("grid_", "threshold_", "mean_", "modulation_", "width_") if hasattr(self, name)}
        return {"params": {"alpha": self.alpha, "method": self.method, "grid_size": self.grid_size,
                           "band_train_fraction": self.band_train_fraction,
                           "modulation_floor": self.modulation_floor, "seed": self.seed}, "learned": learned}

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

    def alarm_bound(self, progress: np.ndarray | float) -> np.ndarray:
        """The value a score must exceed at ``progress`` to alarm: θ plus the tie tolerance."""
        threshold = self.threshold(progress)
        return threshold + TIE_TOLERANCE * np.maximum(1.0, np.abs(threshold))

    def exceeds(self, scores: np.ndarray | float, progress: np.ndarray | float) -> np.ndarray | bool:
        """Whether ``scores`` at normalised times ``progress`` are above θ (beyond the tie tolerance); NaN never is."""
        with np.errstate(invalid="ignore"):
            return np.asarray(scores) > self.alarm_bound(progress)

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
