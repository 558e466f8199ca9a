"""Speed of the Tri-Info signals against a per-window loop over the infomeasure package.

Groups (compare rows within a group; ``make bench`` prints medians):

* ``offline-1000``: all eight metrics for 1,000 rollouts x 300 steps (W=30, k=5, d=7), both cores.
  Goal: <= 30 s.
* ``offline-rollout``: one such rollout, ours vs infomeasure called once per window and metric.
  Goal: >= 80x.
* ``online``: one streaming update of the three Tri-Info metrics, ours vs three infomeasure calls on
  the current window. Goals: <= 50 us median, >= 20x.
"""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import Rollout, RolloutSet
from harness.info import METRICS, TRIPLET, SignalCache, WindowedMetrics, rolloutset_metrics, windowed_metrics

STEPS, DIM, WINDOW, K = 300, 7, 30, 5
infomeasure = pytest.importorskip("infomeasure")


def _trajectory(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=(STEPS, DIM)), axis=0) * 0.1, rng.normal(size=(STEPS, DIM))


def _infomeasure_metric(metric: str, s: np.ndarray, a: np.ndarray) -> float:
    options = {"k": K, "noise_level": 0, "base": "e"}
    entropy = lambda x: infomeasure.entropy(x, approach="kl", **options)  # noqa: E731
    mi = lambda x, y: infomeasure.mutual_information(x, y, approach="ksg", **options)  # noqa: E731
    now_s, now_a, next_s, next_a = s[:-1], a[:-1], s[1:], a[1:]
    return {"h_s": lambda: entropy(s), "h_a": lambda: entropy(a), "i_s_a": lambda: mi(s, a),
            "i_a_s1": lambda: mi(now_a, next_s), "i_as_s1": lambda: mi(np.hstack([now_a, now_s]), next_s),
            "i_ss1_a": lambda: mi(np.hstack([now_s, next_s]), now_a), "i_s_s1": lambda: mi(now_s, next_s),
            "i_a_a1": lambda: mi(now_a, next_a)}[metric]()


def _infomeasure_rollout(states: np.ndarray, actions: np.ndarray, metrics=METRICS) -> np.ndarray:
    out = np.full((len(states), len(metrics)), np.nan)
    for t in range(K + 1, len(states)):
        start = max(0, t - WINDOW + 1)
        for column, metric in enumerate(metrics):
            out[t, column] = _infomeasure_metric(metric, states[start:t + 1], actions[start:t + 1])
    return out


@pytest.fixture(scope="module")
def thousand_rollouts() -> RolloutSet:
    rollouts = []
    for index in range(1000):
        states, actions = _trajectory(index)
        rollouts.append(Rollout(episode_id=f"ep-{index}", policy="p", env="sim:t", task="t", domain="sim/bench",
                                seed=index, success=True, actions=actions, state_emb=states, action_emb=actions))
    return RolloutSet(rollouts)


@pytest.mark.benchmark(group="offline-1000")
def test_offline_1000_rollouts_all_metrics(benchmark, thousand_rollouts):
    result = benchmark.pedantic(rolloutset_metrics, args=(thousand_rollouts,),
                                kwargs={"window": WINDOW, "k": K, "n_jobs": 2, "cache": SignalCache(None)},
                                rounds=3, iterations=1, warmup_rounds=0)
    assert len(result) == 1000 and result[0].shape == (STEPS, 8)


@pytest.mark.benchmark(group="offline-rollout")
def test_offline_one_rollout_ours(benchmark):
    states, actions = _trajectory(0)
    benchmark(windowed_metrics, states, actions, window=WINDOW, k=K)


@pytest.mark.benchmark(group="offline-rollout")
def test_offline_one_rollout_infomeasure(benchmark):
    states, actions = _trajectory(0)
    reference = benchmark.pedantic(_infomeasure_rollout, args=(states, actions), rounds=3, iterations=1)
    ours = windowed_metrics(states, actions, window=WINDOW, k=K)
    np.testing.assert_allclose(ours[K + 1:], reference[K + 1:], atol=1e-9)


def _warm_monitor(states: np.ndarray, actions: np.ndarray) -> WindowedMetrics:
    monitor = WindowedMetrics(window=WINDOW, k=K, metrics=TRIPLET)
    for t in range(WINDOW):
        monitor.update(states[t], actions[t])
    return monitor


@pytest.mark.benchmark(group="online")
def test_online_update_ours(benchmark):
    states, actions = _trajectory(1)
    monitor = _warm_monitor(states, actions)
    steps = iter(range(10**9))

    def update():
        t = WINDOW + next(steps) % (STEPS - WINDOW)
        return monitor.update(states[t], actions[t])

    benchmark.pedantic(update, rounds=3000, iterations=1, warmup_rounds=100)


@pytest.mark.benchmark(group="online")
def test_online_update_infomeasure(benchmark):
    states, actions = _trajectory(1)
    steps = iter(range(10**9))

    def update():
        t = WINDOW + next(steps) % (STEPS - WINDOW)
        window_s, window_a = states[t - WINDOW + 1:t + 1], actions[t - WINDOW + 1:t + 1]
        return [_infomeasure_metric(metric, window_s, window_a) for metric in TRIPLET]

    benchmark.pedantic(update, rounds=300, iterations=1, warmup_rounds=10)
