"""``scripted``: the environment's scripted expert with configurable Gaussian action noise, and the identity encoder.

The expert (``env.make_expert()``) acts on the privileged observation; each
action gets independent N(0, ``noise``²) noise per dimension (the gripper
included), from a generator seeded by the episode seed, and is clipped to
[-1, 1]. ``noise=0`` reproduces the expert exactly. Noise of about 0.3–0.6
gives natural failures (see the README's policy-diversity recipe).

**Identity encoder.** The expert has no learned features, so its embeddings
are its inputs and outputs: ``state_emb`` = the observation (``state`` then
``env_state``) in fixed, task-independent units, so that dimensions are
comparable: joint positions and velocities divided by π, positions (names
ending in ``_pos``) relative to the embodiment's workspace centre
(:attr:`plugins.envs.tasks.Embodiment.workspace_centre`: (0.615, 0, 0) on the
Panda) divided by 0.2 m, quaternions and entries that are already fractions
(:data:`UNITLESS`: the Sawyer's finger opening, the Meta-World task one-hot)
unchanged, other lengths divided by 0.05 m;
``action_emb`` = ``latent`` = the executed (noisy, clipped) action. One call
per step (``exec_horizon`` 1), so both embeddings are per step (the
contract's default ``embedding_rate``), no sampled chunks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.contracts import PolicyPlugin, StepRecord

POSITION_SCALE, LENGTH_SCALE = 0.2, 0.05
#: Observation entries already in [0, 1] (no length): the identity encoder leaves them as they are.
UNITLESS = frozenset({"gripper", "task_onehot"})


class ScriptedPolicy(PolicyPlugin):
    """The env's expert plus action noise of standard deviation ``noise``; needs the env (``env=``)."""

    exec_horizon = 1

    def __init__(self, *, env: Any, noise: float = 0.0) -> None:
        if env is None:
            raise ValueError("the scripted policy needs the environment (env=...) to build its expert")
        if noise < 0:
            raise ValueError(f"noise must be >= 0, got {noise}")
        self.noise = float(noise)
        self.expert = env.get_wrapper_attr("make_expert")()
        layouts = env.get_wrapper_attr("state_layout") + env.get_wrapper_attr("env_state_layout")
        centre = np.array(env.get_wrapper_attr("task").embodiment.workspace_centre)
        self._offset, self._scale = _normalisation(layouts, centre)
        self._record: StepRecord | None = None
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self._rng = np.random.default_rng([int(seed), 0x5C1])
        self._record = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action = np.asarray(self.expert.act(obs), np.float32)
        if self.noise:
            action = np.clip(action + self._rng.normal(0.0, self.noise, action.shape), -1.0, 1.0).astype(np.float32)
        state = np.concatenate([obs["state"], obs["env_state"]]).astype(np.float64)
        self._record = StepRecord(action, ((state - self._offset) / self._scale).astype(np.float32), action,
                                  latent=action)
        return action

    def last_record(self) -> StepRecord:
        if self._record is None:
            raise RuntimeError("scripted: last_record() before the first act()")
        return self._record


def _normalisation(layout: tuple[tuple[str, int], ...], centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry offset and scale of the identity encoder for an observation ``layout`` of (name, size), positions
    centred on ``centre``."""
    offsets, scales = [], []
    for name, size in layout:
        if name in ("qpos", "qvel"):
            offset, scale = np.zeros(size), np.full(size, np.pi)
        elif name.endswith("_pos"):
            offset, scale = centre[:size], np.full(size, POSITION_SCALE)
        elif name.endswith("_quat") or name in UNITLESS:
            offset, scale = np.zeros(size), np.ones(size)
        else:
            offset, scale = np.zeros(size), np.full(size, LENGTH_SCALE)
        offsets.append(offset)
        scales.append(scale)
    return np.concatenate(offsets), np.concatenate(scales)
