"""Environment plugins: every task steps offline under the shared convention, experts succeed, episodes repeat.

ManiSkill envs cost seconds to build, so each task's env is built once per module and reset per test.
The full 20-seed expert check is slow-marked; the default run uses a few seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
from harness.errors import UnknownPluginError
from harness.registry import default_registry
from plugins.envs.tasks import FAMILIES, STATE_LAYOUT, TASKS
from tests.helpers import EnvCache

TASK_IDS = [spec.env_id for spec in TASKS if spec.embodiment.name == "panda"]  # ALOHA: tests/test_envs_aloha.py
_ENVS = EnvCache()
_env = _ENVS.get


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    _ENVS.close()


def _expert_episode(env, seed: int) -> tuple[bool, int]:
    expert = env.make_expert()
    obs, info = env.reset(seed=seed)
    expert.reset(seed)
    for step in range(env.max_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    return bool(info["success"]), step + 1


def test_every_task_is_registered():
    assert set(TASK_IDS) <= set(harness.registered("envs"))


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_every_task_steps_under_the_convention(env_id):
    env = _env(env_id)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"state", "env_state"}
    assert obs["state"].shape == (sum(size for _, size in STATE_LAYOUT),)
    assert obs["env_state"].shape == (sum(size for _, size in FAMILIES[env.task.family].env_state),)
    assert env.action_space.shape == ((7,) if FAMILIES[env.task.family].rotation else (4,))
    assert info["success"] is False and info["failure_mode"] == "none" and info["failure_onset"] is None
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0)
        assert obs in env.observation_space
        assert isinstance(info["success"], bool) and isinstance(reward, float)
    parts = env.split_observation(obs)
    assert 0.4 < parts["tcp_pos"][0] < 0.8 and abs(np.linalg.norm(parts["tcp_quat"]) - 1) < 1e-4
    assert not truncated and env.max_steps == env.task.max_steps


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_expert_succeeds_on_a_few_seeds(env_id):
    results = [_expert_episode(_env(env_id), seed) for seed in range(3)]
    assert sum(success for success, _ in results) >= 2, results


@pytest.mark.slow
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_expert_succeeds_on_90_percent_of_20_seeds(env_id):
    results = [_expert_episode(_env(env_id), seed) for seed in range(20)]
    assert sum(success for success, _ in results) >= 18, results


@pytest.mark.parametrize("env_id", ["pybullet:stack_cube", "maniskill:PickCube-v1"])
def test_same_seed_and_injection_give_an_identical_trajectory(env_id):
    env = _env(env_id)

    def trajectory(seed: int) -> np.ndarray:
        expert = env.make_expert()
        obs, _ = env.reset(seed=seed, options={"inject": "drift:onset=3", "randomize": {"friction": (0.5, 1.5)}})
        expert.reset(seed)
        rows = []
        for _ in range(15):
            action = expert.act(obs)
            rows.append(np.concatenate([obs["state"], obs["env_state"], action]))
            obs, *_ = env.step(action)
        return np.array(rows)

    first = trajectory(4)
    trajectory(5)  # another episode in between must not leak into the next one
    assert np.array_equal(first, trajectory(4))
    assert not np.array_equal(first, trajectory(5))


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown pybullet task 'lift_cube'; known tasks: pick_cube, push_cube"):
        default_registry().resolve("envs", "pybullet:pick_cube")().make("lift_cube", seed=0)
    with pytest.raises(UnknownPluginError, match="Did you mean 'pybullet:pick_cube'"):
        harness.make_env("pybullet:pick_cub", seed=0)


def test_bad_options_name_the_task_and_option():
    with pytest.raises(ValueError, match="pybullet:pick_cube: unknown control 'joint'"):
        harness.make_env("pybullet:pick_cube", seed=0, control="joint")
    with pytest.raises(ValueError, match="unknown randomize option.*'gravity'"):
        harness.make_env("pybullet:pick_cube", seed=0, randomize={"gravity": (1, 2)})
    with pytest.raises(ValueError, match=r"takes actions of shape \(4,\)"):
        _env("pybullet:pick_cube").step(np.zeros(7))
    with pytest.raises(ValueError, match="needs rotation control"):
        harness.make_env("maniskill:LiftPegUpright-v1", seed=0, control="ee_delta_pos")
