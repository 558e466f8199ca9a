"""Small, seeded, synthetic rollouts with labelled failures, for tests, conformance checks and the demo.

Successful episodes follow a smooth random walk in action space; the state
integrates the actions. Failed episodes switch, at ``failure_onset``, into one
of two modes:

* ``freeze``: the policy repeats one action exactly (its action embedding is
  constant, which exercises the tie handling of k-NN estimators);
* ``drift``: actions become erratic and the state embedding wanders off;
* ``phantom_grasp``: actions carry on smoothly but the state stops responding
  to them (only observation noise moves it), an action-state decoupling.

Every array field is filled, including ``obs_state``, ``latent`` and
``sampled_chunks``: at every policy call (every ``exec_horizon`` steps, held
in between) N noisy predictions of the next H actions. Sample 0 is the
executed chunk, exact over its first ``exec_horizon`` steps. After the onset of
a failure the samples spread out and each call's predictions shift by a fresh
random offset, so consecutive chunks disagree (temporal inconsistency).
"""

from __future__ import annotations

import numpy as np

from harness.data.rollout import Rollout
from harness.data.rolloutset import RolloutSet

FAILURE_MODES = ("freeze", "drift", "phantom_grasp")


def make_synthetic_rollouts(
    n_episodes: int = 24,
    *,
    seed: int = 0,
    length: tuple[int, int] = (40, 60),
    failure_rate: float = 0.5,
    action_dim: int = 4,
    state_dim: int = 6,
    state_emb_dim: int = 16,
    action_emb_dim: int = 12,
    n_samples: int = 4,
    chunk_horizon: int = 5,
    exec_horizon: int = 2,
    optional_fields: bool = True,
    policy: str = "synthetic",
    env: str = "synthetic:reach",
    domain: str = "sim/synthetic",
    id_prefix: str = "synthetic",
) -> RolloutSet:
    """``n_episodes`` rollouts, the first ``round(failure_rate * n)`` of them failures.

    The same arguments always give the same arrays. ``length`` is the
    inclusive range episode lengths are drawn from.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if not 0.0 <= failure_rate <= 1.0:
        raise ValueError(f"failure_rate must be in [0, 1], got {failure_rate}")
    if not 1 <= exec_horizon <= chunk_horizon:
        raise ValueError(f"exec_horizon must be in 1..chunk_horizon={chunk_horizon}, got {exec_horizon}")
    if length[0] < 2 or length[1] < length[0]:
        raise ValueError(f"length must be a range (lo, hi) with 2 <= lo <= hi, got {length}")
    projection_rng = np.random.default_rng([seed, 2**31])
    action_to_state = projection_rng.normal(size=(action_dim, state_dim)) / np.sqrt(action_dim)
    state_projection = projection_rng.normal(size=(state_dim, state_emb_dim)) / np.sqrt(state_dim)
    action_projection = projection_rng.normal(size=(action_dim, action_emb_dim)) / np.sqrt(action_dim)
    n_failures = round(failure_rate * n_episodes)
    rollouts = []
    for index in range(n_episodes):
        rng = np.random.default_rng([seed, index])
        steps = int(rng.integers(length[0], length[1] + 1))
        failed = index < n_failures
        mode = FAILURE_MODES[index % len(FAILURE_MODES)] if failed else None
        onset = int(rng.integers(steps // 3, max(steps // 3 + 1, 2 * steps // 3))) if failed else None
        actions = _smooth_walk(rng, steps, action_dim)
        drift = np.zeros((steps, state_emb_dim))
        if mode == "freeze":
            actions[onset:] = actions[onset]
        elif mode == "drift":
            actions[onset:] += rng.normal(scale=1.5, size=(steps - onset, action_dim))
            drift[onset:] = np.cumsum(rng.normal(scale=0.5, size=(steps - onset, state_emb_dim)), axis=0)
        effect = actions.copy()
        if mode == "phantom_grasp":
            effect[onset:] = 0.0
        states = 0.3 * np.cumsum(effect, axis=0) @ action_to_state + rng.normal(scale=0.01, size=(steps, state_dim))
        state_emb = np.tanh(states @ state_projection) + drift + rng.normal(scale=0.01, size=(steps, state_emb_dim))
        action_emb = np.tanh(actions @ action_projection)
        if mode != "freeze":
            action_emb = action_emb + rng.normal(scale=0.05, size=action_emb.shape)
        optional = {}
        if optional_fields:
            optional = {
                "obs_state": states,
                "latent": np.concatenate([state_emb, action_emb], axis=1),
                "sampled_chunks": _sampled_chunks(rng, actions, onset, n_samples, chunk_horizon, exec_horizon),
            }
        rollouts.append(Rollout(
            episode_id=f"{id_prefix}-{seed}-{index:04d}", policy=policy, env=env, task=env.split(":")[-1],
            domain=domain, seed=seed * 100_003 + index, success=not failed, actions=actions,
            state_emb=state_emb.astype(np.float32), action_emb=action_emb.astype(np.float32),
            exec_horizon=exec_horizon if optional_fields else None, failure_mode=mode, failure_onset=onset,
            meta={"generator": "harness.data.synthetic"}, **optional,
        ))
    return RolloutSet(rollouts)


def _sampled_chunks(rng: np.random.Generator, actions: np.ndarray, onset: int | None, n_samples: int,
                    horizon: int, exec_horizon: int) -> np.ndarray:
    steps, action_dim = actions.shape
    calls = np.arange(0, steps, exec_horizon)
    future = np.stack([actions[np.minimum(np.arange(t, t + horizon), steps - 1)] for t in calls])
    failing = calls >= onset if onset is not None else np.zeros(len(calls), dtype=bool)
    spread = np.where(failing, 0.5, 0.05)
    noise = rng.normal(size=(len(calls), n_samples, horizon, action_dim)) * spread[:, None, None, None]
    noise[:, 0, :exec_horizon] = 0.0
    offsets = rng.normal(scale=0.5, size=(len(calls), 1, 1, action_dim)) * failing[:, None, None, None]
    return np.repeat(future[:, None] + noise + offsets, exec_horizon, axis=0)[:steps]


def _smooth_walk(rng: np.random.Generator, steps: int, dim: int) -> np.ndarray:
    velocity = np.zeros(dim)
    out = np.empty((steps, dim))
    for t in range(steps):
        velocity = 0.9 * velocity + rng.normal(scale=0.1, size=dim)
        out[t] = np.clip(velocity, -1.0, 1.0)
    return out
