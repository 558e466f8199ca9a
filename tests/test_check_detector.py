"""check_detector passes a conforming detector and catches each kind of contract violation."""

from __future__ import annotations

import numpy as np
import pytest

from harness.contracts import Detector, StepRecord
from harness.errors import MonitorUnavailableError
from harness.testing import check_detector


class ChunkSpread(Detector):
    """Reference detector: running mean of the spread of sampled chunks, offset by the training mean."""

    requires = ("sampled_chunks",)

    def __init__(self, scale: float = 1.0):
        self.scale = scale

    def fit(self, train, *, seed=0):
        self._check_rollouts(train)
        self.offset_ = float(np.mean([self._spread(r.sampled_chunks).mean() for r in train]))
        return self

    @staticmethod
    def _spread(chunks):
        return chunks.std(axis=1).mean(axis=(1, 2))

    def score(self, rollouts):
        self._check_fitted()
        self._check_rollouts(rollouts)
        out = []
        for rollout in rollouts:
            spread = self._spread(rollout.sampled_chunks) - self.offset_
            out.append(self.scale * np.cumsum(spread) / np.arange(1, rollout.length + 1))
        return out

    def monitor(self):
        return _SpreadMonitor(self)


class _SpreadMonitor:
    def __init__(self, detector):
        self.detector = detector
        self.reset()

    def reset(self):
        self.total, self.count = 0.0, 0

    def update(self, record: StepRecord) -> float:
        self.total += float(self.detector._spread(record.sampled_chunks[None])[0]) - self.detector.offset_
        self.count += 1
        return self.detector.scale * self.total / self.count


def test_conforming_detector_passes_every_check():
    passed = check_detector(ChunkSpread)
    assert len(passed) == 9
    assert check_detector(ChunkSpread(scale=2.0)) == passed


def test_instance_is_left_untouched():
    detector = ChunkSpread()
    check_detector(detector)
    assert not detector.is_fitted()


class NoFittedCheck(ChunkSpread):
    def score(self, rollouts):
        self.offset_ = getattr(self, "offset_", 0.0)
        return super().score(rollouts)


class WrongLength(ChunkSpread):
    def score(self, rollouts):
        return [s[:-1] for s in super().score(rollouts)]


class NotDeterministic(ChunkSpread):
    def fit(self, train, *, seed=0):
        super().fit(train, seed=seed)
        self.offset_ += np.random.default_rng().normal()
        return self


class BatchDependent(ChunkSpread):
    def score(self, rollouts):
        scores = super().score(rollouts)
        mean = np.mean(np.concatenate(scores))
        return [s - mean for s in scores]


class IgnoresMissingField(ChunkSpread):
    requires = ("sampled_chunks", "latent")

    def _check_rollouts(self, rollouts):
        pass


class ChangesParams(ChunkSpread):
    def fit(self, train, *, seed=0):
        self.scale = 3.0
        return super().fit(train, seed=seed)


class MonitorDisagrees(ChunkSpread):
    def monitor(self):
        monitor = super().monitor()
        update = monitor.update
        monitor.update = lambda record: update(record) + 0.1
        return monitor


class NoMonitorLeaks(ChunkSpread):
    def monitor(self):
        raise MonitorUnavailableError("none")

    def score(self, rollouts):
        self._check_fitted()
        return super().score(rollouts)


class FitsInInit(ChunkSpread):
    def __init__(self, scale: float = 1.0):
        super().__init__(scale)
        self.offset_ = 0.0


class HidesParameter(ChunkSpread):
    def __init__(self, scale: float = 1.0, window: int = 5):
        super().__init__(scale)
        self._window = window


class SpeaksFromStepFive(ChunkSpread):
    """No opinion (NaN) before step 5, online and offline alike: conforming."""

    def score(self, rollouts):
        return [np.where(np.arange(len(s)) < 5, np.nan, s) for s in super().score(rollouts)]

    def monitor(self):
        monitor = super().monitor()
        update = monitor.update
        monitor.update = lambda record: (lambda value: np.nan if monitor.count <= 5 else value)(update(record))
        return monitor


class InfiniteWarmUp(ChunkSpread):
    def score(self, rollouts):
        return [np.where(np.arange(len(s)) < 5, -np.inf, s) for s in super().score(rollouts)]


class NeverSpeaks(ChunkSpread):
    def score(self, rollouts):
        return [np.full(len(s), np.nan) for s in super().score(rollouts)]


class MonitorSpeaksEarly(SpeaksFromStepFive):
    def monitor(self):
        return ChunkSpread.monitor(self)


def test_no_opinion_as_nan_passes_every_check():
    assert len(check_detector(SpeaksFromStepFive)) == 9


@pytest.mark.parametrize(("detector", "check"), [
    (InfiniteWarmUp, "scores"),
    (NeverSpeaks, "scores"),
    (MonitorSpeaksEarly, "monitor"),
    (NoFittedCheck, "not-fitted"),
    (WrongLength, "scores"),
    (NotDeterministic, "determinism"),
    (BatchDependent, "batch-independence"),
    (IgnoresMissingField, "missing-field"),
    (ChangesParams, "fit"),
    (MonitorDisagrees, "monitor"),
    (FitsInInit, "params"),
    (HidesParameter, "params"),
])
def test_each_violation_is_caught_by_its_check(detector, check):
    with pytest.raises(AssertionError, match=rf"check_detector\[{check}\]"):
        check_detector(detector)


def test_missing_field_message_points_at_the_fix():
    with pytest.raises(AssertionError, match=r"expected MissingFieldError \(call self._check_rollouts\)"):
        check_detector(IgnoresMissingField)


def test_a_detector_without_monitor_is_fine():
    assert len(check_detector(NoMonitorLeaks)) == 9


def test_non_detectors_are_refused():
    with pytest.raises(TypeError, match="needs a harness.contracts.Detector"):
        check_detector(object())
