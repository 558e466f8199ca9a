"""ALOHA steps per second, one core (``make bench``): without rendering and with the top camera only.

Each round replays the expert's planned episodes on an env built once; planning (the mocap rehearsal,
about half a second per episode) happens before timing, so the figure is the env's own stepping rate
(injections and labels included). Goals from the issue, without rendering: transfer cube >= 500 steps/s,
insertion >= 400 steps/s. The measured rate is in ``extra_info``.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness

EPISODES = 3


def _planned_actions(env, seeds: range) -> list[np.ndarray]:
    """Each seed's expert actions, planned once from the episode's first observation."""
    plans = []
    for seed in seeds:
        expert = env.make_expert()
        obs, _ = env.reset(seed=seed)
        expert.reset(seed)
        plans.append(np.stack([expert.act(obs) for _ in range(env.max_steps)]))
    return plans


@pytest.mark.parametrize("obs_mode", ["state", "rgb"])
@pytest.mark.parametrize("env_id", ["aloha:transfer_cube", "aloha:insertion"])
def test_steps_per_second(benchmark, env_id, obs_mode):
    env = harness.make_env(env_id, seed=0, obs_mode=obs_mode)
    seeds = range(EPISODES if obs_mode == "state" else 1)
    plans = _planned_actions(env, seeds)
    steps_per_episode = env.max_steps if obs_mode == "state" else 40
    totals = {"steps": 0, "rounds": 0}

    def episodes() -> None:
        for seed, actions in zip(seeds, plans):
            env.reset(seed=seed)
            for action in actions[:steps_per_episode]:
                _, _, terminated, truncated, _ = env.step(action)
                totals["steps"] += 1
                if terminated or truncated:
                    break
        totals["rounds"] += 1

    benchmark.pedantic(episodes, rounds=3, warmup_rounds=1)
    env.close()
    per_round = totals["steps"] / totals["rounds"]
    benchmark.extra_info["steps_per_second"] = round(per_round / benchmark.stats.stats.median, 1)
    print(f"\n{env_id} ({obs_mode}): {benchmark.extra_info['steps_per_second']} steps/s")
