"""check_detector passes a conforming detector and catches each kind of contract violation."""

from __future__ import annotations

import numpy as np
import pytest

from harness.contracts import Capabilities, Detector, StepRecord
from harness.testing import check_detector


class ChunkSpread(Detector):
    """Reference detector: running mean of the spread of sampled chunks, offset by the training mean."""

    requires = ("sampled_chunks",)
    capabilities = Capabilities(streaming=True)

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

    def monitor(self, *, source=None):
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


BASE_CHECKS = 9  # every detector's checks; each declared capability adds its own


def test_conforming_detector_passes_every_check():
    passed = check_detector(ChunkSpread)
    assert len(passed) == BASE_CHECKS + 1 and passed[-1] == "check_monitor_matches_score"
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
    def monitor(self, *, source=None):
        monitor = super().monitor()
        update = monitor.update
        monitor.update = lambda record: update(record) + 0.1
        return monitor


class NoMonitor(ChunkSpread):
    capabilities = Capabilities()
    monitor = Detector.monitor


class UndeclaredMonitor(ChunkSpread):
    capabilities = Capabilities()


class DeclaredMonitorMissing(NoMonitor):
    capabilities = Capabilities(streaming=True)


class MonitorWithoutSource(ChunkSpread):
    def monitor(self):
        return super().monitor()


class Saved(ChunkSpread):
    """Persistence declared and implemented."""

    capabilities = Capabilities(streaming=True, persistence=True)

    def get_state(self):
        return {"offset": self.offset_}

    def set_state(self, state):
        self.offset_ = float(state["offset"])


class SavesTheWrongState(Saved):
    def get_state(self):
        return {"offset": 0.0}


class WithSignals(ChunkSpread):
    """Per-step signals and a diagnosis declared and implemented."""

    capabilities = Capabilities(streaming=True, signals=True, diagnosis=True)
    signal_names = ("spread",)

    def normalised_signals(self, rollouts):
        return [self._spread(r.sampled_chunks)[:, None] - self.offset_ for r in rollouts]

    def calibrate(self, calibration, *, alpha):
        return self

    def diagnose(self, rollouts):
        from harness.detect.diagnosis import Diagnosis

        return [Diagnosis("freeze", {}, ()) for _ in rollouts]


class SignalsOfTheWrongWidth(WithSignals):
    signal_names = ("spread", "missing")


class DiagnosesAnUnknownMode(WithSignals):
    def diagnose(self, rollouts):
        from harness.detect.diagnosis import Diagnosis

        return [Diagnosis("gremlins", {}, ()) for _ in rollouts]


class NativeRule(ChunkSpread):
    capabilities = Capabilities(streaming=True, native_calibration=True)

    def calibrate_native(self, calibration, *, alpha):
        self.limit_ = 0.0
        return self

    def native_alarm_steps(self, rollouts):
        return [next((t for t, v in enumerate(s) if v > self.limit_), None) for s in self.score(rollouts)]


class NativeRuleAlarmsAfterTheEnd(NativeRule):
    def native_alarm_steps(self, rollouts):
        return [r.length for r in rollouts]


class SuccessesOnly(ChunkSpread):
    capabilities = Capabilities(streaming=True, fit_outcomes="successes")

    def fit(self, train, *, seed=0):
        return super().fit(train.successes(), seed=seed)


class ClaimsSuccessesButNeedsFailures(ChunkSpread):
    capabilities = Capabilities(streaming=True, fit_outcomes="successes")

    def fit(self, train, *, seed=0):
        super().fit(train, seed=seed)
        self.offset_ += float(np.concatenate([r.sampled_chunks.ravel() for r in train.failures()]).mean())
        return self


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

    def monitor(self, *, source=None):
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
    def monitor(self, *, source=None):
        return ChunkSpread.monitor(self)


def test_no_opinion_as_nan_passes_every_check():
    assert len(check_detector(SpeaksFromStepFive)) == BASE_CHECKS + 1


@pytest.mark.parametrize(("detector", "capability_checks"), [
    (Saved, ["check_monitor_matches_score", "check_persistence"]),
    (WithSignals, ["check_signals", "check_diagnosis", "check_monitor_matches_score"]),
    (NativeRule, ["check_monitor_matches_score", "check_native_calibration"]),
    (SuccessesOnly, ["check_monitor_matches_score", "check_fits_on_successes_only"]),
])
def test_each_declared_capability_is_checked(detector, capability_checks):
    assert check_detector(detector)[BASE_CHECKS:] == capability_checks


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
    (DeclaredMonitorMissing, "capabilities"),
    (MonitorWithoutSource, "monitor"),
    (SavesTheWrongState, "persistence"),
    (SignalsOfTheWrongWidth, "signals"),
    (DiagnosesAnUnknownMode, "diagnosis"),
    (NativeRuleAlarmsAfterTheEnd, "native"),
    (ClaimsSuccessesButNeedsFailures, "fit-outcomes"),
])
def test_each_violation_is_caught_by_its_check(detector, check):
    with pytest.raises(AssertionError, match=rf"check_detector\[{check}\]"):
        check_detector(detector)


def test_missing_field_message_points_at_the_fix():
    with pytest.raises(AssertionError, match=r"expected MissingFieldError \(call self._check_rollouts\)"):
        check_detector(IgnoresMissingField)


def test_a_detector_without_monitor_is_fine():
    assert len(check_detector(NoMonitor)) == BASE_CHECKS


def test_a_method_defined_but_not_declared_warns():
    with pytest.warns(UserWarning, match=r"defines \['monitor'\] but does not declare Capabilities\(streaming=True\)"):
        assert "check_monitor_matches_score" not in check_detector(UndeclaredMonitor)


def test_non_detectors_are_refused():
    with pytest.raises(TypeError, match="needs a harness.contracts.Detector"):
        check_detector(object())
