"""STAC (Sentinel's statistical temporal action consistency) as a native, training-free detector.

Registered ids: ``stac`` (MMD² between the overlapping parts of consecutive
calls' sampled chunks) and ``stac-single`` (the same on the executed chunks
alone). The score at a step is the cumulative sum of the per-call values up
to that step's call (:mod:`harness.info.chunks` has the definitions).

Besides the harness's functional CP, STAC has its own rule
(:meth:`calibrate_native`, Sentinel's official ``ep_iid_cum``): the threshold
is ``np.quantile`` (linear interpolation, not a finite-sample index) at level
1 − α of the per-episode maximum cumulative score of the calibration
successes; a rollout alarms at the first step whose cumulative score reaches it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Self

import numpy as np

from harness.contracts import Capabilities, Detector, StepRecord
from harness.data import RolloutSet
from plugins.detectors.native import QuantileRule
from harness.detect.fixed_signals import training_sources
from harness.detect.pipeline import resolve_source
from harness.info import chunks


class StacDetector(Detector):
    """Cumulative STAC. ``variant``: ``"stac"`` (sampled chunks, N ≥ 2) or ``"stac-single"`` (executed chunks).

    ``gamma`` is the RBF bandwidth rule (``"median"``, ``"inverse_dim"`` or a
    number); ``drop_gripper`` leaves ``gripper_dims`` out of the distance
    (MMD variant). Learned: ``sources_`` (per training source, its policy name and
    call period, for the monitor) and, after :meth:`calibrate_native`, ``native_rule_``.
    """

    requires = ("sampled_chunks",)
    capabilities = Capabilities(streaming=True, native_calibration=True, fit_outcomes="any")
    field_hints: ClassVar[dict[str, str]] = {"sampled_chunks": chunks.SAMPLES_HINT}

    def __init__(self, variant: str = "stac", gamma: str | float = "median", drop_gripper: bool = False,
                 gripper_dims: Sequence[int] = (-1,)) -> None:
        if variant not in ("stac", "stac-single"):
            raise ValueError(f"variant must be 'stac' or 'stac-single', got {variant!r}")
        self.variant = variant
        self.gamma = gamma
        self.drop_gripper = drop_gripper
        self.gripper_dims = tuple(gripper_dims)

    def _check_rollouts(self, rollouts: RolloutSet) -> None:
        super()._check_rollouts(rollouts)
        chunks.check_chunk_rollouts(rollouts, self.variant)

    def _per_call(self, calls: np.ndarray, exec_horizon: int | None) -> np.ndarray:
        return chunks.chunk_scores(self.variant, calls, exec_horizon, self.gamma,
                                   self.gripper_dims if self.drop_gripper else ())

    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        """Training-free: only checks the rollouts and remembers each policy's call period."""
        self._check_rollouts(train)
        self.sources_ = training_sources(train)
        return self

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        self._check_fitted()
        self._check_rollouts(rollouts)
        return [np.cumsum(chunks.per_step(self._per_call(chunks.calls_of(r), r.exec_horizon), r.length,
                                          r.exec_horizon, hold=False)) for r in rollouts]

    def calibrate_native(self, calibration: RolloutSet, *, alpha: float = 0.05) -> Self:
        """Sentinel's rule at q = 1 − α on the calibration successes' maximum cumulative scores."""
        self._check_fitted()
        self.native_rule_ = QuantileRule(alpha).fit(self.score(calibration.successes()))
        return self

    def native_alarm_steps(self, rollouts: RolloutSet) -> list[int | None]:
        if not hasattr(self, "native_rule_"):
            raise ValueError("call calibrate_native(calibration rollouts) before native_alarm_steps()")
        return [self.native_rule_.alarm_step(curve) for curve in self.score(rollouts)]

    def monitor(self, *, source: str | None = None) -> _CumulativeStacMonitor:
        """A streaming monitor of the cumulative score for one training policy's call period (``source``: its name)."""
        self._check_fitted()
        served = resolve_source(source, {s: name for s, (name, _) in self.sources_.items()})
        return _CumulativeStacMonitor(chunks.ChunkStream(self._per_call, self.sources_[served][1]))


class _CumulativeStacMonitor:
    def __init__(self, stream: chunks.ChunkStream) -> None:
        self._stream = stream
        self.reset()

    def reset(self) -> None:
        self._stream.reset()
        self._total = 0.0

    def update(self, record: StepRecord) -> float:
        value, new_call = self._stream.update(record.sampled_chunks)
        if new_call:
            self._total += value
        return self._total
