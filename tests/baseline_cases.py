"""Synthetic rollouts whose failures show up in one chosen field only, to test each baseline on its own signal.

Every episode has the same length (so length cannot leak the label), every
field is filled, and every other episode fails. From a random onset on, a
failure carries the requested ``effects``:

* ``"actions"``: the action embeddings turn erratic;
* ``"state"``: the state embeddings move to a region no success visits;
* ``"latent"``: the latent moves likewise (the latent is otherwise its own random walk);
* ``"inconsistent"``: each call's sampled chunks shift by a fresh offset (temporal inconsistency);
* ``"spread"``: the sampled chunks spread out (uncertainty) but stay consistent;
* ``"wide"``: the sampled chunks are spread out from the first step on, so consecutive calls never disagree;
* ``"privileged"``: the privileged state ``obs_state`` (otherwise its own random walk) moves to a region no
  success visits, as a misplaced object would: what only the oracle reads;
* ``"oscillate"``: the executed actions (not their embeddings) swing back and forth step by step;
* ``"freeze"``: the executed actions and the recorded state stop changing (a stalled robot).

With no effects, failures are drawn exactly like successes: a detector can only be at chance.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harness.data import Rollout, RolloutSet

EFFECTS = ("actions", "state", "latent", "inconsistent", "spread", "wide", "privileged", "oscillate", "freeze")


def _walk(rng: np.random.Generator, steps: int, dim: int, scale: float = 0.1) -> np.ndarray:
    return np.cumsum(rng.normal(scale=scale, size=(steps, dim)), axis=0)


def make_case(effects: Sequence[str] = (), *, n: int = 80, seed: int = 0, length: int = 60, exec_horizon: int = 2,
              horizon: int = 6, n_samples: int = 12, action_dim: int = 3, emb_dim: int = 8,
              policy: str = "case") -> RolloutSet:
    unknown = set(effects) - set(EFFECTS)
    if unknown:
        raise ValueError(f"unknown effects {sorted(unknown)}")
    rollouts = []
    for index in range(n):
        rng = np.random.default_rng([seed, index])
        failed = index % 2 == 0
        onset = int(rng.integers(length // 3, 2 * length // 3))
        active = set(effects) if failed else set()
        actions = np.tanh(_walk(rng, length, action_dim, 0.15))
        action_emb = np.tanh(actions @ rng.normal(size=(action_dim, emb_dim))) + rng.normal(
            scale=0.05, size=(length, emb_dim))
        state_emb = np.tanh(_walk(rng, length, emb_dim)) + rng.normal(scale=0.05, size=(length, emb_dim))
        latent = np.tanh(_walk(rng, length, emb_dim)) + rng.normal(scale=0.05, size=(length, emb_dim))
        if "actions" in active:
            action_emb[onset:] += rng.normal(scale=1.0, size=(length - onset, emb_dim))
        if "state" in active:
            state_emb[onset:] += 3.0
        if "latent" in active:
            latent[onset:] += 2.0
        calls = np.arange(0, length, exec_horizon)
        future = np.stack([actions[np.minimum(np.arange(t, t + horizon), length - 1)] for t in calls])
        after = calls >= onset
        spread = np.where((after & ("spread" in active)) | ("wide" in active), 0.5, 0.05)
        noise = rng.normal(size=(len(calls), n_samples, horizon, action_dim)) * spread[:, None, None, None]
        offsets = rng.normal(scale=0.5, size=(len(calls), 1, 1, action_dim)) * (
            after & ("inconsistent" in active))[:, None, None, None]
        noise[:, 0, :exec_horizon] = 0.0
        sampled = np.repeat(future[:, None] + noise + offsets, exec_horizon, axis=0)[:length]
        obs_state = np.tanh(_walk(rng, length, 6)) + rng.normal(scale=0.05, size=(length, 6))
        if "privileged" in active:
            obs_state[onset:] += 2.0
        if "oscillate" in active:
            actions = actions.copy()
            actions[onset:] += 0.3 * (-1.0) ** np.arange(length - onset)[:, None]
        if "freeze" in active:
            actions, obs_state = actions.copy(), obs_state.copy()
            actions[onset:], obs_state[onset:] = actions[onset], obs_state[onset]
        rollouts.append(Rollout(
            episode_id=f"{policy}-{seed}-{index:03d}", policy=policy, env="case:task", task="task", domain="sim/case",
            seed=index, success=not failed, actions=actions, state_emb=state_emb, action_emb=action_emb,
            latent=latent, sampled_chunks=sampled, obs_state=obs_state, exec_horizon=exec_horizon,
            failure_onset=onset if failed else None))
    return RolloutSet(rollouts)
