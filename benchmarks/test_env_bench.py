"""Environment steps per second with the scripted expert, state observations, one core (``make bench``).

Each round runs whole expert episodes (resets included) on an env built once. Targets from the issue:
ManiSkill PickCube >= 300 steps/s, PyBullet >= 500 steps/s; the measured rate is in ``extra_info``.
"""

from __future__ import annotations

import time

import pytest

import harness

EPISODES = 10


@pytest.mark.parametrize("env_id", ["maniskill:PickCube-v1", "maniskill:PushCube-v1", "pybullet:pick_cube",
                                    "pybullet:push_cube"])
def test_expert_steps_per_second(benchmark, env_id):
    env = harness.make_env(env_id, seed=0)
    expert = env.make_expert()
    totals = {"steps": 0, "seconds": 0.0}

    def episodes() -> None:
        start = time.perf_counter()
        for seed in range(EPISODES):
            obs, _ = env.reset(seed=seed)
            expert.reset(seed)
            done = False
            while not done:
                obs, _, terminated, truncated, _ = env.step(expert.act(obs))
                totals["steps"] += 1
                done = terminated or truncated
        totals["seconds"] += time.perf_counter() - start

    benchmark.pedantic(episodes, rounds=3, warmup_rounds=1)
    env.close()
    benchmark.extra_info["steps_per_second"] = round(totals["steps"] / totals["seconds"], 1)
    print(f"\n{env_id}: {benchmark.extra_info['steps_per_second']} steps/s with the expert")


@pytest.mark.parametrize("control_mode", ["pd_ee_delta_pos", "pd_joint_delta_pos"])
def test_raw_maniskill_pickcube_steps_per_second(benchmark, control_mode):
    """The reference for the adapter: ManiSkill's own PickCube env stepping zero actions, no failbench code.

    ``pd_ee_delta_pos`` is the controller the adapter uses; ``pd_joint_delta_pos`` (ManiSkill's default,
    no IK) bounds what the simulator itself does on one core.
    """
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401  (registers the tasks)
    import numpy as np

    env = gym.make("PickCube-v1", obs_mode="state", reward_mode="none", control_mode=control_mode,
                   sim_backend="cpu", render_backend="sapien_cpu")
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    steps = 50 * EPISODES

    def episodes() -> None:
        for seed in range(EPISODES):
            env.reset(seed=seed)
            for _ in range(steps // EPISODES):
                env.step(action)

    benchmark.pedantic(episodes, rounds=3, warmup_rounds=1)
    benchmark.extra_info["steps_per_second"] = round(steps / benchmark.stats.stats.median, 1)
    env.close()
