"""One calibrated online monitor for every detector: ``harness.monitor(detector, calibration, alpha, horizon)``.

A control loop wants one answer per step: should it stop? :func:`monitor` calibrates the band variant of
functional CP (the harness's headline rule, the one every matrix cell uses) on the fitted detector's scores of
successful calibration rollouts, and returns a :class:`CalibratedMonitor` whose :meth:`~CalibratedMonitor.update`
takes one :class:`~harness.contracts.StepRecord` and reports a :class:`MonitorStep`:

* ``score``: the detector's score for this step, the value :meth:`Detector.score` gives offline (NaN while the
  detector has no opinion yet);
* ``threshold``: θ at this step's progress ``t / (horizon − 1)``, the calibrated bound that ``score`` is held to;
* ``alarm``: whether ``score`` is above ``threshold`` at this step;
* ``alarmed``: whether any step of the episode so far alarmed (the first-alarm rule the benchmark scores).

Detectors that declare ``streaming`` (:class:`~harness.contracts.Capabilities`) are stepped through their
:meth:`~harness.contracts.Detector.monitor`; a detector with
only a batch ``score`` is rescored on the episode so far at every step (exact, but quadratic in the episode's
length, so meant for replay and tests rather than a fast loop).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness.contracts import Detector, StepRecord, capabilities_of
from harness.data import Rollout, RolloutSet
from harness.detect.conformal import FunctionalCP


@dataclass(frozen=True)
class MonitorStep:
    """What :meth:`CalibratedMonitor.update` reports for one step (see the module notes)."""

    score: float
    threshold: float
    alarm: bool
    alarmed: bool


class CalibratedMonitor:
    """A fitted detector with a calibrated threshold, consuming one step at a time (see :func:`monitor`)."""

    def __init__(self, detector: Detector, threshold: FunctionalCP, horizon: int, template: Rollout,
                 source: str | None = None) -> None:
        if horizon < 2:
            raise ValueError(f"horizon (the expected episode length) must be at least 2, got {horizon}")
        self.detector = detector
        self.cp = threshold
        self.horizon = horizon
        self._template = template
        self._stream: Any = detector.monitor(source=source) if capabilities_of(detector).streaming else None
        self.reset()

    @property
    def streaming(self) -> bool:
        """Whether steps go through the detector's own streaming monitor (else the batch score is recomputed)."""
        return self._stream is not None

    def reset(self) -> None:
        """Start a new episode."""
        if self._stream is not None:
            self._stream.reset()
        self._records: list[StepRecord] = []
        self._alarmed = False

    def update(self, record: StepRecord) -> MonitorStep:
        """Consume one step's record and report its score, threshold and alarm."""
        t = len(self._records)
        self._records.append(record)
        score = float(self._stream.update(record) if self._stream is not None else self._batch_score())
        progress = min(t / (self.horizon - 1), 1.0)
        threshold = float(self.cp.threshold(progress))
        alarm = bool(self.cp.exceeds(score, progress))
        self._alarmed |= alarm
        return MonitorStep(score=score, threshold=threshold, alarm=alarm, alarmed=self._alarmed)

    def _batch_score(self) -> float:
        records = self._records
        optional = {name: np.stack([getattr(r, name) for r in records])
                    for name in ("latent", "sampled_chunks", "obs_state") if getattr(records[0], name) is not None}
        so_far = dataclasses.replace(
            self._template, episode_id=f"{self._template.episode_id}/online",
            actions=np.stack([r.action for r in records]),
            state_emb=np.stack([r.state_emb for r in records]), action_emb=np.stack([r.action_emb for r in records]),
            obs_state=optional.get("obs_state"), latent=optional.get("latent"),
            sampled_chunks=optional.get("sampled_chunks"),
            failure_mode=None, failure_onset=None)
        return float(self.detector.score(RolloutSet([so_far]))[0][-1])


def monitor(detector: Detector, calibration: RolloutSet, alpha: float, horizon: int, *,
            source: str | None = None, method: str = "band") -> CalibratedMonitor:
    """A calibrated online monitor of the fitted ``detector``.

    ``calibration`` holds rollouts of the monitored source that the detector was not trained on; its successes
    calibrate the threshold (``method``: ``band``, the harness's headline rule, or the paper's ``pointwise``)
    at level ``alpha``. ``horizon`` is the expected episode length, which maps steps to progress. ``source``
    names the trained source for detectors fitted per source.
    """
    successes = calibration.successes().load()
    if len(successes) == 0:
        raise ValueError("the calibration rollouts hold no success; the threshold is fitted on successes")
    threshold = FunctionalCP(alpha, method=method).fit(detector.score(successes))
    return CalibratedMonitor(detector, threshold, horizon, successes[0], source)
