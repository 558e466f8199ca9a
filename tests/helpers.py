"""Small builders shared by the tests."""

from __future__ import annotations

import numpy as np

from harness.data import Rollout


def make_rollout(episode_id: str = "ep-0", length: int = 10, **changes) -> Rollout:
    """A small valid rollout; keyword arguments override fields."""
    rng = np.random.default_rng(abs(hash(episode_id)) % 2**32)
    fields = dict(
        episode_id=episode_id, policy="p", env="sim:task", task="task", domain="sim/test", seed=0, success=True,
        actions=rng.normal(size=(length, 3)), state_emb=rng.normal(size=(length, 5)).astype(np.float32),
        action_emb=rng.normal(size=(length, 4)).astype(np.float32),
    )
    fields.update(changes)
    return Rollout(**fields)
