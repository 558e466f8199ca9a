"""Throughput of the rollout store: appending episodes, reading headers, loading arrays.

Run with ``make bench``. Episodes are the size of a real ManiSkill rollout: 300 steps, 7-d actions and
256-d state and action embeddings.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from harness.data import Rollout, RolloutStore

STEPS, EMBEDDING = 300, 256


def _rollout(index: int) -> Rollout:
    rng = np.random.default_rng(index)
    return Rollout(episode_id=f"ep-{index:06d}", policy="p", env="sim:t", task="t", domain="sim/bench", seed=index,
                   success=bool(index % 2), actions=rng.normal(size=(STEPS, 7)),
                   state_emb=rng.normal(size=(STEPS, EMBEDDING)).astype(np.float32),
                   action_emb=rng.normal(size=(STEPS, EMBEDDING)).astype(np.float32))


@pytest.fixture
def filled_store(tmp_path) -> RolloutStore:
    store = RolloutStore(tmp_path / "store", create=True)
    store.extend(_rollout(i) for i in range(200))
    return store


def test_append_one_episode(benchmark, tmp_path):
    store = RolloutStore(tmp_path / "store", create=True)
    counter = itertools.count()
    rollouts = {}

    def setup():
        index = next(counter)
        rollouts[index] = _rollout(index)
        return (rollouts[index],), {}

    benchmark.pedantic(store.append, setup=setup, rounds=50)


def test_read_headers_of_200_episodes(benchmark, filled_store):
    benchmark(lambda: len(RolloutStore(filled_store.path).read()))


def test_load_one_episode(benchmark, filled_store):
    benchmark(filled_store.load, "ep-000100")
