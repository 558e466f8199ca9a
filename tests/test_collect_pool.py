"""The episode runner and the crash-isolating pool: results, determinism across processes, crashes, hangs."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from harness.collect import EpisodePool, EpisodeSpec, expert_policy, run_episode, summarize_errors

ENV = "pybullet:push_cube"


class _Sabotaged:
    """The expert, except that at step ``at`` it kills its own process, hangs, sleeps or raises."""

    def __init__(self, env, how: str, at: int = 3) -> None:
        self.expert, self.how, self.at, self.t = expert_policy(env), how, at, 0

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self.t = 0

    def act(self, obs):
        self.t += 1
        if self.t == self.at:
            if self.how == "crash":
                os.kill(os.getpid(), signal.SIGKILL)
            if self.how == "hang":
                time.sleep(3600)
            if self.how == "raise":
                raise RuntimeError("policy exploded")
        if self.how == "slow":
            time.sleep(0.2)
        return self.expert.act(obs)


def crashing(env):
    return _Sabotaged(env, "crash")


def hanging(env):
    return _Sabotaged(env, "hang")


def raising(env):
    return _Sabotaged(env, "raise")


def slow(env):
    return _Sabotaged(env, "slow")


@pytest.fixture(scope="module")
def pool():
    with EpisodePool(2, timeout_s=20) as pool:
        yield pool


def test_run_episode_returns_per_step_arrays():
    result = run_episode(EpisodeSpec(ENV, 1, inject="knock:onset=2"))
    assert not result.errored and result.success and result.terminated
    assert result.observations["state"].shape == (result.length, 25)
    assert result.actions.shape == (result.length, 4) and result.step_success.shape == (result.length,)
    assert result.step_success[-1] and not result.step_success[0]
    assert result.failure_mode == "knock" and result.failure_onset == 2


def test_pool_results_equal_in_process_results(pool):
    specs = [EpisodeSpec(ENV, seed, inject="drift:onset=2") for seed in range(4)]
    results = pool.run(specs)
    assert [r.seed for r in results] == [0, 1, 2, 3]
    for spec, result in zip(specs, results):
        local = run_episode(spec)
        assert np.array_equal(local.actions, result.actions)
        assert np.array_equal(local.observations["env_state"], result.observations["env_state"])
        assert result.failure_mode == "drift"


def test_a_worker_crash_errors_that_episode_only(pool):
    restarts = pool.restarts
    results = pool.run([EpisodeSpec(ENV, 0), EpisodeSpec(ENV, 1, policy=crashing), EpisodeSpec(ENV, 2),
                        EpisodeSpec(ENV, 3)])
    assert [r.errored for r in results] == [False, True, False, False]
    assert results[1].error_kind == "crash" and "SIGKILL" in results[1].error
    assert all(r.success for i, r in enumerate(results) if i != 1)
    assert pool.restarts == restarts + 1


def test_a_worker_killed_from_outside_mid_episode(pool):
    killer = threading.Timer(1.5, lambda: [os.kill(pid, signal.SIGKILL) for pid in pool.worker_pids()])
    killer.start()
    results = pool.run([EpisodeSpec(ENV, seed, policy=slow) for seed in range(2)])
    killer.join()
    assert all(r.error_kind == "crash" for r in results)
    after = pool.run([EpisodeSpec(ENV, 0)])
    assert after[0].success


def test_a_hang_times_out_and_the_run_goes_on():
    with EpisodePool(1, timeout_s=3) as pool:
        start = time.monotonic()
        results = pool.run([EpisodeSpec(ENV, 0, policy=hanging), EpisodeSpec(ENV, 1)])
    assert results[0].error_kind == "timeout" and "within 3 s" in results[0].error
    assert results[1].success and time.monotonic() - start < 20


def test_errors_are_summarised(pool):
    results = pool.run([EpisodeSpec(ENV, 0, policy=raising), EpisodeSpec(ENV, 1), EpisodeSpec("pybullet:nope", 0)])
    summary = summarize_errors(results)
    assert summary.errored == 2 and summary.by_kind == {"exception": 2}
    text = str(summary)
    assert "2 of 3 episodes errored (2 exception)" in text
    assert "RuntimeError: policy exploded" in text and "no environment registered as 'pybullet:nope'" in text
    assert str(summarize_errors(results[1:2])) == "1 episodes, no errors"
