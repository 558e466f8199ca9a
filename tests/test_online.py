"""harness.monitor: one calibrated online monitor for every detector, streaming or batch-only."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import harness
from harness.contracts import step_records
from harness.data import RolloutSet, RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.conformal import progress_of

SCRIPT = Path(__file__).parents[1] / "scripts" / "replay_monitor.py"


@pytest.fixture(scope="module")
def parts():
    return make_synthetic_rollouts(60, seed=0, length=(30, 40)).split((0.6, 0.2, 0.2), seed=0)


@pytest.mark.parametrize("detector_id, params, streaming", [
    ("var", {"hidden_size": 8, "epochs": 2}, True),
    ("tri-info-summary", {"projection": "pca"}, False),  # no streaming monitor: the batch score is recomputed
])
def test_the_monitor_replays_the_offline_scores_and_alarms(parts, detector_id, params, streaming):
    train, calibration, test = parts
    detector = harness.make_detector(detector_id, **params).fit(train, seed=0)
    rollout = test.failures().load()[0]
    monitor = harness.monitor(detector, calibration, 0.2, horizon=rollout.length)
    assert monitor.streaming is streaming
    steps = [monitor.update(record) for record in step_records(rollout)]
    offline = detector.score(RolloutSet([rollout]))[0]
    np.testing.assert_allclose([s.score for s in steps], offline, rtol=1e-6, atol=1e-9, equal_nan=True)
    progress = progress_of(rollout.length)
    np.testing.assert_allclose([s.threshold for s in steps], monitor.cp.threshold(progress))
    assert [s.alarm for s in steps] == list(monitor.cp.exceeds(offline, progress))
    assert [s.alarmed for s in steps] == list(np.logical_or.accumulate([s.alarm for s in steps]))
    assert not any(s.alarm for s in steps if np.isnan(s.score))  # no opinion never alarms
    first = next((t for t, s in enumerate(steps) if s.alarm), None)
    assert first == monitor.cp.alarm_step(offline)
    monitor.reset()  # a new episode starts from scratch: the same replay gives the same steps
    again = [monitor.update(record) for record in step_records(rollout)]
    np.testing.assert_allclose([s.score for s in again], [s.score for s in steps], equal_nan=True)
    assert [s.alarmed for s in again] == [s.alarmed for s in steps]


def test_the_monitor_refuses_what_it_cannot_calibrate(parts):
    train, calibration, _ = parts
    detector = harness.make_detector("var", hidden_size=8, epochs=2).fit(train, seed=0)
    with pytest.raises(ValueError, match="no success"):
        harness.monitor(detector, calibration.failures(), 0.2, horizon=40)
    with pytest.raises(ValueError, match="horizon"):
        harness.monitor(detector, calibration, 0.2, horizon=1)


def test_the_replay_example_streams_a_stored_rollout(tmp_path):
    store = RolloutStore(tmp_path / "store", create=True)
    store.extend(make_synthetic_rollouts(60, seed=0, policy="scripted(noise=1.0)", length=(30, 40)))
    done = subprocess.run([sys.executable, str(SCRIPT), "--store", str(tmp_path / "store"), "--param",
                           "hidden_size=8", "--param", "epochs=2"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert "var at α = 0.2, streaming" in done.stdout and "score threshold  alarm  alarmed" in done.stdout
    assert "streamed scores equal the offline scores" in done.stdout
