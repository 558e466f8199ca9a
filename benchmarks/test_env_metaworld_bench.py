"""Meta-World steps per second with the scripted expert in the loop, one core (``make bench``).

Three tasks of different cost: ``reach-v3`` (the hand alone), ``drawer-close-v3`` (a slide joint) and
``pick-place-v3`` (a free object in contact with the fingers). Each round runs full-length episodes (500
steps, so every round steps the same number of times) with the expert acting on failbench observations;
the figure is env plus expert, injections and labels included. Goal from the issue: at least 500 steps/s on
reach-like tasks. The measured rate is in ``extra_info``.
"""

from __future__ import annotations

import pytest

import harness

EPISODES = 2


@pytest.mark.parametrize("env_id", ["metaworld:reach-v3", "metaworld:drawer-close-v3", "metaworld:pick-place-v3"])
def test_expert_steps_per_second(benchmark, env_id):
    env = harness.make_env(env_id, seed=0, terminate_on_success=False)
    expert = env.make_expert()
    totals = {"steps": 0, "rounds": 0}

    def episodes() -> None:
        for seed in range(EPISODES):
            obs, _ = env.reset(seed=seed)
            expert.reset(seed)
            truncated = False
            while not truncated:
                obs, _, _, truncated, _ = env.step(expert.act(obs))
                totals["steps"] += 1
        totals["rounds"] += 1

    benchmark.pedantic(episodes, rounds=3, warmup_rounds=1)
    env.close()
    per_round = totals["steps"] / totals["rounds"]
    benchmark.extra_info["steps_per_second"] = round(per_round / benchmark.stats.stats.median, 1)
    print(f"\n{env_id}: {benchmark.extra_info['steps_per_second']} steps/s")
