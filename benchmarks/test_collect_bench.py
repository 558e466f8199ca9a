"""Collection throughput and Diffusion call latency (``make bench``).

* Throughput: ``collect`` with a default-size ACT (dim_model 256, ff 1024, chunk 20, 10 steps per call) on
  ManiSkill PickCube, state observations, 2 warm workers (goal >= 300 env steps/s), episodes appended to a
  store. The checkpoint is trained for one step: speed does not depend on what it learned, and an untrained
  policy runs every episode to the 50-step limit. Worker start-up (imports, env, checkpoint load) is
  excluded by a warm-up round; the rate is in ``extra_info``.
* Latency: one ``lerobot-diffusion`` call (down_dims (64, 128, 256), horizon 16, DDIM 10 steps) sampling
  N = 16 chunks, with embedding capture, one torch thread.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import harness
from harness.collect import EpisodePool
from harness.collect.collector import PolicyRef, collect
from plugins.policies.training import train_policy

EPISODES_PER_ROUND = 8


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoints")
    train_policy("lerobot-act", "maniskill:PickCube-v1", root / "act", demos=2, steps=1)
    train_policy("lerobot-diffusion", "pybullet:pick_cube", root / "diffusion", demos=2, steps=1)
    return root


def test_collection_throughput_act_maniskill(benchmark, checkpoints, tmp_path):
    policy = PolicyRef("lerobot-act", str(checkpoints / "act"))
    seeds = itertools.count(0, EPISODES_PER_ROUND)
    totals = {"steps": 0, "seconds": 0.0}
    with EpisodePool(2, timeout_s=300) as pool:
        def one_round() -> None:
            seed = next(seeds)
            summary = collect("maniskill:PickCube-v1", policy, tmp_path / f"store-{seed}",
                              episodes=EPISODES_PER_ROUND, seed=seed, pool=pool)
            assert summary.written == EPISODES_PER_ROUND and summary.errors.errored == 0
            totals["steps"] += summary.steps
            totals["seconds"] += summary.wall_s

        one_round()  # warm-up: workers import torch and sapien, build the env and load the checkpoint
        totals.update(steps=0, seconds=0.0)
        benchmark.pedantic(one_round, rounds=3)
    benchmark.extra_info["steps_per_second"] = round(totals["steps"] / totals["seconds"], 1)
    print(f"\ncollection, ACT on maniskill:PickCube-v1, 2 workers: {benchmark.extra_info['steps_per_second']} steps/s")


def test_diffusion_call_latency_16_samples(benchmark, checkpoints):
    env = harness.make_env("pybullet:pick_cube", seed=0)
    policy = harness.make_policy("lerobot-diffusion", checkpoint=checkpoints / "diffusion", env=env, samples=16,
                                 exec_horizon=1)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    benchmark.pedantic(policy.act, args=(obs,), rounds=20, warmup_rounds=2)
    assert policy.last_record().sampled_chunks.shape == (16, 15, 4)
    assert np.isfinite(policy.last_record().action_emb).all()
    env.close()
