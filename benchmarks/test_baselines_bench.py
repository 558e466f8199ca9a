"""Speed of the baseline detectors, with tri-info as the reference in the same run.

* ``baseline-score``: offline scoring of 20 rollouts x 200 steps (4,000 steps) by a fitted detector
  at its default network sizes; ``extra_info["per_step_us"]`` is the median divided by the steps.
* ``baseline-monitor-step``: one online step, for the detectors that offer a streaming monitor.
* ``baseline-fit`` (slow-marked; ``pytest benchmarks -m slow --benchmark-only``): fitting with the
  default parameters on 300 rollouts x 200 steps, one round each.

Data: synthetic rollouts with 256-d state and action embeddings (a 512-d latent), 16 sampled chunks of
16 steps per call, executed 8 steps at a time.
"""

from __future__ import annotations

import numpy as np
import pytest

from harness import make_detector
from harness.contracts import StepRecord
from harness.data.synthetic import make_synthetic_rollouts
from harness.errors import MonitorUnavailableError

BASELINES = ["safe-mlp", "safe-lstm", "stac", "stac-single", "gru-stac", "fiper-ace", "fiper", "fail-detect",
             "fail-detect-rnd", "var", "knn", "cos", "grad", "tri-info"]
SHAPE = {"length": (200, 200), "state_emb_dim": 256, "action_emb_dim": 256, "n_samples": 16, "chunk_horizon": 16,
         "exec_horizon": 8}
QUICK_FIT = {"epochs": 1}


def _rollouts(n: int, seed: int, prefix: str):
    return make_synthetic_rollouts(n, seed=seed, id_prefix=prefix, **SHAPE)


@pytest.fixture(scope="module")
def test_set():
    return _rollouts(20, 1, "test")


@pytest.fixture(scope="module")
def small_train():
    return _rollouts(24, 0, "train")


def _quick(name: str, train):
    params = dict(QUICK_FIT) if "epochs" in make_detector(name).get_params() else {}
    if name == "tri-info":
        params["vae_epochs"] = 1
    return make_detector(name, **params).fit(train, seed=0)


@pytest.mark.benchmark(group="baseline-score")
@pytest.mark.parametrize("name", BASELINES)
def test_score_4000_steps(benchmark, name, small_train, test_set):
    detector = _quick(name, small_train)
    detector.score(test_set)
    benchmark(detector.score, test_set)
    steps = sum(info.length for info in test_set.infos)
    benchmark.extra_info["per_step_us"] = benchmark.stats.stats.median / steps * 1e6


@pytest.mark.benchmark(group="baseline-monitor-step")
@pytest.mark.parametrize("name", BASELINES)
def test_monitor_step(benchmark, name, small_train, test_set):
    detector = _quick(name, small_train)
    try:
        monitor = detector.monitor()
    except MonitorUnavailableError:
        pytest.skip(f"{name} has no streaming monitor")
    rollout = test_set[0]
    records = [StepRecord(action=rollout.actions[t], state_emb=rollout.state_emb[t],
                          action_emb=rollout.action_emb[t], latent=rollout.latent[t],
                          sampled_chunks=rollout.sampled_chunks[t]) for t in range(rollout.length)]
    for record in records[:40]:
        monitor.update(record)
    steps = iter(range(10**9))

    def step():
        t = next(steps) % rollout.length
        if t == 0:
            monitor.reset()
        return monitor.update(records[t])

    result = benchmark(step)
    assert np.isfinite(result)


@pytest.mark.slow
@pytest.mark.benchmark(group="baseline-fit")
@pytest.mark.parametrize("name", BASELINES)
def test_fit_300_rollouts_x_200_steps(benchmark, name):
    train = _rollouts(300, 0, "fit")
    detector = benchmark.pedantic(lambda: make_detector(name).fit(train, seed=0), rounds=1, iterations=1)
    assert detector.is_fitted()
