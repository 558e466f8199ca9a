"""FIPER (Römer et al. 2025), this project's reconstruction: RND-OE and windowed ACE, both calibrated on successes.

No FIPER code is public; the definition follows baselines.md §11, from the paper's abstract:

* RND-OE: random network distillation on the state embedding at each policy
  call, trained on the training successes only; the indicator is its squared
  prediction error;
* ACE: the action-chunk entropy of the call's sampled chunks (:mod:`harness.info.chunks`);
* each indicator is averaged over the last ``window`` calls and held through a
  call's steps; before the first full window of calls it is NaN (no opinion
  yet, as for every windowed detector);
* native rule (:meth:`FiperDetector.calibrate_native`): each windowed
  indicator gets a one-sided functional CP band fitted on the calibration
  successes, and a rollout alarms at the first step where *both* exceed their bands.

For the harness's common evaluation, the per-step score is
min(z_RND, z_ACE), each indicator z-scored with the training successes'
statistics: a continuous "both are high" that the functional CP calibrates
like any other score. The registered ``fiper-ace`` is the ACE signal in the
shared GRU pipeline instead (:mod:`plugins.detectors.scores`).
"""

from __future__ import annotations

from typing import ClassVar, Self

import numpy as np

from harness.contracts import Capabilities, Detector
from harness.data import Rollout, RolloutSet
from harness.detect.conformal import FunctionalCP, progress_of
from plugins.detectors.density import RandomNetworkDistillation
from harness.info import chunks


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each position; NaN until ``window`` values exist."""
    totals = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    means = (totals[ends] - totals[starts]) / (ends - starts)
    return np.where(ends >= window, means, np.nan)


class FiperDetector(Detector):
    """Native FIPER. ``window``: calls averaged; RND network and training sizes as in
    :class:`~plugins.detectors.density.RandomNetworkDistillation`.

    Learned: ``rnd_`` (on the state embedding), ``stats_`` (mean, std of each
    windowed indicator over the training successes), ``bound_shapes_`` and,
    after :meth:`calibrate_native`, ``bands_``.
    """

    requires = ("state_emb", "sampled_chunks")
    bound_fields = ("state_emb",)
    capabilities = Capabilities(native_calibration=True, fit_outcomes="successes")
    field_hints: ClassVar[dict[str, str]] = {"sampled_chunks": chunks.SAMPLES_HINT}

    def __init__(self, window: int = 5, hidden_size: int = 256, epochs: int = 30, batch_size: int = 256,
                 learning_rate: float = 1e-3) -> None:
        if window < 1:
            raise ValueError(f"window must be at least 1, got {window}")
        self.window = window
        self.hidden_size = hidden_size
        self.epochs = epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate

    def _check_rollouts(self, rollouts: RolloutSet) -> None:
        super()._check_rollouts(rollouts)
        chunks.check_chunk_rollouts(rollouts, "ace")

    def _indicators(self, rollout: Rollout) -> np.ndarray:
        """Windowed (RND-OE, ACE) per step, (T, 2)."""
        steps = chunks.call_steps(rollout.length, rollout.exec_horizon)
        per_call = [self.rnd_.score_samples(rollout.state_emb[steps]), chunks.ace(rollout.sampled_chunks[steps])]
        return np.stack([chunks.per_step(trailing_mean(values, self.window), rollout.length, rollout.exec_horizon,
                                         hold=True) for values in per_call], axis=1)

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        self._check_rollouts(train)
        successes = train.successes().load()
        if len(successes) == 0:
            raise ValueError("FIPER calibrates and trains on successful rollouts only, and the training set has none")
        self._bind_shapes(train)
        self.rnd_ = RandomNetworkDistillation(hidden_size=self.hidden_size, epochs=self.epochs,
                                              batch_size=self.batch_size, learning_rate=self.learning_rate)
        self.rnd_.fit(np.vstack([r.state_emb for r in successes]), seed=seed)
        pooled = np.vstack([self._indicators(r) for r in successes])
        pooled = pooled[np.isfinite(pooled).all(axis=1)]
        if len(pooled) == 0:
            raise ValueError(f"no training success is long enough for a full window of {self.window} calls")
        std = pooled.std(axis=0)
        self.stats_ = (pooled.mean(axis=0), np.where(std > 0, std, 1.0))
        return self

    def _standardised(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        self._check_shapes(rollouts)
        mean, std = self.stats_
        return [(self._indicators(r) - mean) / std for r in rollouts]

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return [z.min(axis=1) for z in self._standardised(rollouts)]

    def calibrate_native(self, calibration: RolloutSet, *, alpha: float = 0.1) -> Self:
        """One functional CP band per windowed indicator, on the calibration successes."""
        indicators = self._standardised(calibration.successes())
        self.bands_ = [FunctionalCP(alpha=alpha, method="band").fit([z[:, q] for z in indicators]) for q in (0, 1)]
        return self

    def native_alarm_steps(self, rollouts: RolloutSet) -> list[int | None]:
        """The first step at which both indicators exceed their bands, per rollout."""
        if not hasattr(self, "bands_"):
            raise ValueError("call calibrate_native(calibration rollouts) before native_alarm_steps()")
        out: list[int | None] = []
        for z in self._standardised(rollouts):
            progress = progress_of(len(z))
            both = self.bands_[0].exceeds(z[:, 0], progress) & self.bands_[1].exceeds(z[:, 1], progress)
            above = np.flatnonzero(both)
            out.append(int(above[0]) if len(above) else None)
        return out
