"""FunctionalCP: the finite-sample quantile, its pointwise guarantee, the band's trajectory-level guarantee."""

from __future__ import annotations

import numpy as np
import pytest

from harness.detect.conformal import FunctionalCP, conformal_rank, minimum_band_size, minimum_calibration_size
from harness.errors import NotFittedError


def test_threshold_is_the_finite_sample_order_statistic():
    curves = [np.full(50, float(v)) for v in range(1, 20)]  # n = 19 constant curves 1..19
    cp = FunctionalCP(alpha=0.1, method="pointwise").fit(curves)
    assert conformal_rank(19, 0.1) == 18
    np.testing.assert_allclose(cp.threshold_, 18.0)
    assert cp.grid_[0] == 0 and cp.grid_[-1] == 1 and np.all(np.diff(cp.grid_) > 0)
    assert set(np.linspace(0, 1, 100)) | set(np.linspace(0, 1, 50)) == set(cp.grid_)


def test_calibration_successes_never_alarm_on_their_own_steps_when_theta_is_their_maximum():
    """On rising, concave curves, interpolating twice (curves onto a grid, θ back) would put θ below them."""
    rng = np.random.default_rng(0)
    base = -np.exp(-np.arange(50) / 3.0)  # identical warm-up, steep then flat
    curves = [base + np.r_[np.zeros(10), rng.normal(0, 0.05, 40)] for _ in range(9)]
    cp = FunctionalCP(alpha=0.1, method="pointwise").fit(curves)  # n = 9: θ is the pointwise maximum
    assert conformal_rank(9, 0.1) == 9
    assert [cp.alarm_step(curve) for curve in curves] == [None] * 9
    assert cp.alarm_step(base + 0.01) == 0


def test_curves_of_different_lengths_are_interpolated_on_normalised_time():
    cp = FunctionalCP(alpha=0.5).fit([np.linspace(0, 1, 10), np.linspace(0, 1, 300), np.linspace(0, 1, 37)])
    np.testing.assert_allclose(cp.threshold_, cp.grid_, atol=1e-12)
    assert cp.threshold(0.5) == pytest.approx(0.5)


def test_alarm_is_the_first_step_strictly_above():
    cp = FunctionalCP(alpha=0.5).fit([np.zeros(11)] * 3)
    assert cp.alarm_step(np.array([0, 0, 0.0, 0.1, 5])) == 3
    assert cp.alarm_step(np.zeros(7)) is None
    progress = cp.alarm_progress([np.array([0, 0, 0.0, 0.1, 5]), np.zeros(4)])
    assert progress[0] == pytest.approx(0.75) and np.isnan(progress[1])


def test_too_few_successes_states_the_minimum():
    assert minimum_calibration_size(0.05) == 19 and minimum_calibration_size(0.1) == 9
    assert minimum_band_size(0.05) == 27 and minimum_band_size(0.1) == 13 and minimum_band_size(0.2) == 6
    with pytest.raises(ValueError, match="needs at least 19 successful calibration rollouts with a scored step; "
                                         "got 10"):
        FunctionalCP(alpha=0.05, method="pointwise").fit([np.zeros(5)] * 10)
    with pytest.raises(ValueError, match="method='band'.*i.e. 27 successes with a scored step; got 26"):
        FunctionalCP(alpha=0.05).fit([np.zeros(5)] * 26)
    FunctionalCP(alpha=0.05).fit([np.zeros(5)] * 27)
    with pytest.raises(NotFittedError):
        FunctionalCP().threshold(0.5)


def _successes(rng, n):
    """Exchangeable success score curves: a random level plus a random walk, variable lengths."""
    curves = []
    for _ in range(n):
        length = int(rng.integers(40, 80))
        curves.append(rng.normal() + np.cumsum(rng.normal(scale=0.2, size=length)))
    return curves


@pytest.mark.parametrize("alpha", [0.1, 0.2])
def test_pointwise_threshold_is_exceeded_at_each_time_with_frequency_at_most_alpha(alpha):
    rng = np.random.default_rng(0)
    grid_points = np.linspace(0, 1, 100)[[0, 33, 66, 99]]  # points of the calibration grid
    exceed = np.zeros(len(grid_points))
    trajectory_alarms = 0
    repetitions = 1000
    for _ in range(repetitions):
        cp = FunctionalCP(alpha=alpha, method="pointwise").fit(_successes(rng, 39))
        [new] = _successes(rng, 1)
        values = np.interp(grid_points, np.linspace(0, 1, len(new)), new)
        exceed += values > cp.threshold(grid_points)
        trajectory_alarms += cp.alarm_step(new) is not None
    tolerance = 3.5 * np.sqrt(alpha * (1 - alpha) / repetitions)  # binomial noise of the estimate
    assert (exceed / repetitions <= alpha + tolerance).all()
    # The pointwise threshold does not bound trajectory-level false alarms:
    assert trajectory_alarms / repetitions > alpha + 0.05


@pytest.mark.parametrize("alpha", [0.1, 0.2])
def test_band_bounds_the_fraction_of_successes_that_alarm_anywhere(alpha):
    rng = np.random.default_rng(1)
    alarms = 0
    repetitions = 1000
    for repetition in range(repetitions):
        cp = FunctionalCP(alpha=alpha, method="band", seed=repetition).fit(_successes(rng, 60))
        [new] = _successes(rng, 1)
        alarms += cp.alarm_step(new) is not None
    assert alarms / repetitions <= alpha + 3.5 * np.sqrt(alpha * (1 - alpha) / repetitions)
    assert cp.width_ > 0 and (cp.modulation_ > 0).all()


def test_state_round_trip():
    rng = np.random.default_rng(2)
    for method in ("pointwise", "band"):
        cp = FunctionalCP(alpha=0.1, method=method).fit(_successes(rng, 40))
        again = FunctionalCP.from_state(cp.to_state())
        np.testing.assert_array_equal(again.threshold(np.linspace(0, 1, 7)), cp.threshold(np.linspace(0, 1, 7)))
