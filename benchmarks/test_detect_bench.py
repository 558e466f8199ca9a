"""Speed of the detection pipeline.

* ``monitor-step``: one online step of a fitted tri-info detector: projection, the three streaming
  estimators, three GRU steps at hidden 256, fusion and the threshold lookup. Goal: <= 0.25 ms median
  for estimators + GRUs + fusion + threshold; the variants show what the projection adds (embeddings of
  256 dims for the VAE, as from ACT).
* ``gru-epoch``: one training epoch over 300k steps (1,000 sequences x 300) at hidden 32 and 256.
  Goal: <= 20 s at hidden 32.
"""

from __future__ import annotations

import numpy as np
import pytest

from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.gru import SignalGRU
from plugins.detectors.info import TriInfoDetector


def _fitted(projection: str, embedding: int) -> tuple[TriInfoDetector, object]:
    train = make_synthetic_rollouts(40, seed=0, length=(200, 300), state_emb_dim=embedding,
                                    action_emb_dim=embedding)
    detector = TriInfoDetector(projection=projection, hidden_size=256, epochs=2, vae_epochs=2).fit(train)
    detector.calibrate(make_synthetic_rollouts(40, seed=1, length=(200, 300), state_emb_dim=embedding,
                                               action_emb_dim=embedding, id_prefix="cal"))
    return detector, train[0]


@pytest.mark.benchmark(group="monitor-step")
@pytest.mark.parametrize(("projection", "embedding"), [("none", 7), ("pca", 256), ("vae", 256)])
def test_monitor_step(benchmark, projection, embedding):
    detector, rollout = _fitted(projection, embedding)
    monitor = detector.monitor(horizon=rollout.length)
    for t in range(40):
        monitor.step(rollout.state_emb[t], rollout.action_emb[t])
    steps = iter(range(10**9))

    def step():
        t = 40 + next(steps) % (rollout.length - 40)
        return monitor.step(rollout.state_emb[t], rollout.action_emb[t])

    result = benchmark.pedantic(step, rounds=2000, iterations=1, warmup_rounds=50)
    assert np.isfinite(result.score)


@pytest.mark.benchmark(group="gru-epoch")
@pytest.mark.parametrize("hidden", [32, 256])
def test_gru_training_epoch_300k_steps(benchmark, hidden):
    rng = np.random.default_rng(0)
    labels = np.arange(1000) % 2
    sequences = [rng.normal(size=300) + label * np.linspace(0, 1, 300) for label in labels]
    gru = benchmark.pedantic(lambda: SignalGRU(hidden_size=hidden, epochs=1, batch_size=16).fit(sequences, labels),
                             rounds=2, iterations=1)
    assert len(gru.history_["loss"]) == 1
