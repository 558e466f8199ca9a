"""Failure-mode diagnosis from the Tri-Info signals.

Each signal is compared with the successful calibration rollouts *at the same
progress*: z = (x − μ_success(t)) / σ_success(t), with μ and σ taken on a
normalised time grid. With τ = ``threshold`` (default 2):

* ``freeze``: H(A) low (z < −τ) and I(A;A') low — the policy repeats itself;
* ``drift``: H(A) high (z > τ) and I(A;A') low — actions become erratic;
* ``phantom_grasp``: I(S,S';A) low — actions no longer explain state changes
  (action-state decoupling), usually with I(A;A') low as well;
* ``unknown``: none of these.

The rules are checked in that order. The signals with |z| > τ are reported as
the drivers. A rollout's mode is the majority of the non-unknown step modes
from its first alarm (or, without an alarm, from its highest score) to the end.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Self

import numpy as np

from harness.detect.conformal import fill_gaps, progress_of
from harness.errors import NotFittedError

MODES = ("freeze", "drift", "phantom_grasp", "unknown")
_NEEDED = ("h_a", "i_a_a1", "i_ss1_a")


def can_diagnose(signals: Sequence[str]) -> bool:
    """Whether the mode rules can name a mode from these signals (they read H(A), I(A;A') and I(S,S';A))."""
    return set(_NEEDED) <= set(signals)


@dataclass(frozen=True)
class Diagnosis:
    mode: str
    z: dict[str, float]
    drivers: tuple[str, ...]


class ModeDiagnoser:
    """Progress-aligned z-scores of the signals against calibration successes, and the mode rules."""

    def __init__(self, threshold: float = 2.0, grid_size: int = 100, min_std: float = 1e-3) -> None:
        self.threshold = threshold
        self.grid_size = grid_size
        self.min_std = min_std

    def fit(self, signals: Sequence[str], success_values: Sequence[np.ndarray]) -> Self:
        """``success_values``: one (T, m) array of (normalised) signal values per calibration success."""
        self.signals_ = tuple(signals)
        self.grid_ = np.linspace(0.0, 1.0, self.grid_size)
        curves = np.stack([np.stack([np.interp(self.grid_, progress_of(len(v)), v[:, q])
                                     for q in range(v.shape[1])], axis=1) for v in success_values])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # grid points no success scores: carried below
            mean, std = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
        self.mean_ = np.stack([fill_gaps(self.grid_, mean[:, q]) for q in range(mean.shape[1])], axis=1)
        self.std_ = np.maximum(np.nan_to_num(np.stack([fill_gaps(self.grid_, std[:, q]) for q in range(std.shape[1])],
                                                      axis=1), nan=self.min_std), self.min_std)
        return self

    def to_state(self) -> dict[str, object]:
        return {"params": {"threshold": self.threshold, "grid_size": self.grid_size, "min_std": self.min_std},
                "signals": list(self.signals_), "grid": self.grid_.tolist(), "mean": self.mean_.tolist(),
                "std": self.std_.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> ModeDiagnoser:
        diagnoser = cls(**state["params"])
        diagnoser.signals_ = tuple(state["signals"])
        diagnoser.grid_, diagnoser.mean_, diagnoser.std_ = (np.array(state[k]) for k in ("grid", "mean", "std"))
        return diagnoser

    def z_scores(self, values: np.ndarray, progress: np.ndarray | float) -> np.ndarray:
        """z of (T, m) values at normalised times ``progress`` (or one (m,) row at one time)."""
        if not hasattr(self, "mean_"):
            raise NotFittedError("ModeDiagnoser is not fitted yet: call fit(signals, success values) first")
        position = np.clip(np.atleast_1d(progress), 0.0, 1.0) * (len(self.grid_) - 1)
        low = np.minimum(position.astype(int), len(self.grid_) - 2)
        weight = (position - low)[:, None]
        mean = self.mean_[low] * (1 - weight) + self.mean_[low + 1] * weight
        std = self.std_[low] * (1 - weight) + self.std_[low + 1] * weight
        z = (np.atleast_2d(values) - mean) / std
        return z if np.ndim(values) == 2 else z[0]

    def mode_of(self, z: np.ndarray) -> Diagnosis:
        """The mode for one row of z-scores."""
        named = {signal: float(value) for signal, value in zip(self.signals_, z)}
        drivers = tuple(s for s, value in named.items() if abs(value) > self.threshold)
        mode = "unknown"
        if all(s in named for s in _NEEDED):
            tau = self.threshold
            if named["h_a"] < -tau and named["i_a_a1"] < -tau:
                mode = "freeze"
            elif named["h_a"] > tau and named["i_a_a1"] < -tau:
                mode = "drift"
            elif named["i_ss1_a"] < -tau:
                mode = "phantom_grasp"
        return Diagnosis(mode, named, drivers)

    def diagnose_rollout(self, values: np.ndarray, scores: np.ndarray, alarm_step: int | None) -> Diagnosis:
        """The rollout's mode: the majority step mode from the alarm (or peak scored step) onwards."""
        scored = np.isfinite(scores)
        if alarm_step is None and not scored.any():
            return Diagnosis("unknown", {}, ())
        start = alarm_step if alarm_step is not None else int(np.argmax(np.where(scored, scores, -np.inf)))
        z = self.z_scores(values, progress_of(len(values)))
        steps = [self.mode_of(row) for row in z[start:]]
        votes = Counter(d.mode for d in steps if d.mode != "unknown")
        if not votes:
            return Diagnosis("unknown", steps[0].z, steps[0].drivers)
        mode = votes.most_common(1)[0][0]
        first = next(d for d in steps if d.mode == mode)
        return Diagnosis(mode, first.z, first.drivers)
