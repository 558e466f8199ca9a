"""Small builders shared by the tests."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import harness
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


#: LeRobot config overrides for policies small enough to train in seconds (tests only; see plugins.policies).
TINY_ACT = {"dim_model": 32, "dim_feedforward": 64, "n_heads": 2, "n_encoder_layers": 1, "n_vae_encoder_layers": 1,
            "chunk_size": 10, "n_action_steps": 5}
TINY_DIFFUSION = {"down_dims": [16, 32], "horizon": 8, "n_action_steps": 4, "num_inference_steps": 3,
                  "diffusion_step_embed_dim": 16}


class EnvCache:
    """Envs built once per test module (a ManiSkill or MuJoCo scene takes seconds) and closed at its end."""

    def __init__(self) -> None:
        self._envs: dict[tuple[str, str], Any] = {}

    def get(self, env_id: str, **options: Any) -> Any:
        key = (env_id, repr(sorted(options.items())))
        if key not in self._envs:
            self._envs[key] = harness.make_env(env_id, seed=0, **options)
        return self._envs[key]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def suite_script(name: str) -> ModuleType:
    """A script of benchmarks/suites, imported as a module."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "suites" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
