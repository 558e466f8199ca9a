"""Windowed metrics: the paper's windows, the documented warm-up, batch against streaming, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from harness.info import METRICS, SPECS, TRIPLET, WindowedMetrics, entropy_kl, mi_ksg, windowed_metrics
from harness.info.windows import first_metric_step


def trajectory(steps=80, ds=4, da=3, seed=0, frozen=None):
    rng = np.random.default_rng(seed)
    states = np.cumsum(rng.normal(size=(steps, ds)), axis=0)
    actions = rng.normal(size=(steps, da))
    if frozen is not None:
        actions[frozen:] = actions[frozen]
        states[frozen:] = states[frozen]
    return states, actions


def direct(metric, s, a, k):
    """The metric from the one-shot estimators on one window's samples."""
    now_s, now_a, next_s, next_a = s[:-1], a[:-1], s[1:], a[1:]
    variables = {"h_s": lambda: entropy_kl(s, k), "h_a": lambda: entropy_kl(a, k),
                 "i_s_a": lambda: mi_ksg(s, a, k), "i_a_s1": lambda: mi_ksg(now_a, next_s, k),
                 "i_as_s1": lambda: mi_ksg(np.hstack([now_a, now_s]), next_s, k),
                 "i_ss1_a": lambda: mi_ksg(np.hstack([now_s, next_s]), now_a, k),
                 "i_s_s1": lambda: mi_ksg(now_s, next_s, k), "i_a_a1": lambda: mi_ksg(now_a, next_a, k)}
    return variables[metric]()


def test_ids_and_triplet():
    assert METRICS == ("h_s", "h_a", "i_s_a", "i_a_s1", "i_as_s1", "i_ss1_a", "i_s_s1", "i_a_a1")
    assert TRIPLET == ("h_a", "i_a_a1", "i_ss1_a")
    assert SPECS["i_ss1_a"].quantity == "I(S_t,S_{t+1};A_t)"


@pytest.mark.parametrize("t", [6, 7, 15, 28, 29, 30, 55, 79])
def test_every_metric_equals_the_estimators_on_its_window(t):
    states, actions = trajectory()
    window, k = 30, 5
    grown = windowed_metrics(states, actions, window=window, k=k, warmup="grow")
    full = windowed_metrics(states, actions, window=window, k=k)
    start = max(0, t - window + 1)
    for column, metric in enumerate(METRICS):
        expected = direct(metric, states[start:t + 1], actions[start:t + 1], k)
        assert abs(grown[t, column] - expected) < 1e-10, (metric, t)
        if t >= window - 1:
            assert full[t, column] == grown[t, column], (metric, t)
        else:
            assert np.isnan(full[t, column]), (metric, t)


def test_default_warm_up_scores_from_the_first_full_window():
    states, actions = trajectory(steps=40)
    values = windowed_metrics(states, actions, window=30, k=5)
    assert np.isnan(values[:29]).all() and np.isfinite(values[29:]).all()
    assert np.isnan(windowed_metrics(states[:29], actions[:29], window=30, k=5)).all()
    assert first_metric_step(30, 5) == 29 and first_metric_step(30, 5, "grow") == 6
    with pytest.raises(ValueError, match="warmup must be one of"):
        windowed_metrics(states, actions, warmup="partial")


def test_grown_warm_up_is_nan_until_k_plus_two_samples():
    states, actions = trajectory(steps=40)
    values = windowed_metrics(states, actions, window=30, k=5, warmup="grow")
    assert np.isnan(values[:6]).all() and np.isfinite(values[6:]).all()
    short = windowed_metrics(states[:12], actions[:12], window=30, k=5, warmup="grow")  # shorter than the window
    assert short.shape == (12, 8) and np.isnan(short[:6]).all() and np.isfinite(short[6:]).all()
    assert np.isnan(windowed_metrics(states[:6], actions[:6], window=30, k=5, warmup="grow")).all()


def test_metric_selection_and_order():
    states, actions = trajectory()
    full = windowed_metrics(states, actions)
    chosen = windowed_metrics(states, actions, metrics=("i_a_a1", "h_s"))
    np.testing.assert_array_equal(chosen, full[:, [7, 0]])


@pytest.mark.parametrize("frozen", [None, 40])
@pytest.mark.parametrize("warmup", ["full", "grow"])
def test_streaming_equals_batch_at_every_step(frozen, warmup):
    """Bit for bit, through 70 slides of the window's distance bands and, with a frozen stretch, jittered ties."""
    states, actions = trajectory(steps=90, frozen=frozen)
    batch = windowed_metrics(states, actions, window=20, k=4, warmup=warmup)
    stream = WindowedMetrics(window=20, k=4, warmup=warmup)
    streamed = np.array([stream.update(s, a) for s, a in zip(states, actions)])
    np.testing.assert_array_equal(streamed, batch)
    stream.reset()
    again = np.array([stream.update(s, a) for s, a in zip(states, actions)])
    np.testing.assert_array_equal(again, streamed)


def test_frozen_segment_gives_finite_low_action_entropy():
    states, actions = trajectory(steps=90, frozen=40)
    values = windowed_metrics(states, actions, window=30, k=5, metrics=("h_a", "i_a_a1"))
    assert np.isfinite(values[29:]).all()
    assert values[80, 0] < -50 < values[35, 0]
    assert abs(values[80, 1]) < 0.3


def test_bad_input():
    states, actions = trajectory(steps=40)
    bad = states.copy()
    bad[17, 2] = np.nan
    with pytest.raises(ValueError, match="state_emb has a non-finite value .* in row 17"):
        windowed_metrics(bad, actions)
    with pytest.raises(ValueError, match="k=29 is too large for window=30"):
        windowed_metrics(states, actions, window=30, k=29)
    with pytest.raises(ValueError, match="k=30 is too large"):
        WindowedMetrics(window=30, k=30)
    with pytest.raises(ValueError, match="zero-dimensional"):
        windowed_metrics(np.zeros((40, 0)), actions)
    with pytest.raises(ValueError, match="40 steps but action_emb has 39"):
        windowed_metrics(states, actions[:39])
    with pytest.raises(ValueError, match="unknown metric"):
        windowed_metrics(states, actions, metrics=("h_x",))
    stream = WindowedMetrics()
    stream.update(states[0], actions[0])
    with pytest.raises(ValueError, match="step 1: non-finite"):
        stream.update(bad[17], actions[1])
    with pytest.raises(ValueError, match="step 1: state/action dims"):
        stream.update(states[1][:2], actions[1])
