"""Shared fixtures: small synthetic rollout sets and stores made by the tests themselves."""

from __future__ import annotations

import pytest

from harness.data import RolloutSet, RolloutStore
from harness.data.synthetic import make_synthetic_rollouts


@pytest.fixture
def rollouts() -> RolloutSet:
    return make_synthetic_rollouts(12, seed=3, length=(20, 40))


@pytest.fixture
def store(tmp_path) -> RolloutStore:
    return RolloutStore(tmp_path / "store", create=True)
