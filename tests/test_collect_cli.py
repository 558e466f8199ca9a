"""`failbench collect`: parallel collection into a store, resume after kill -9, errors, and the Ray executor."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness.collect.collector import PolicyRef, collect, plan
from harness.data import RolloutStore
from plugins.policies.training import train_policy
from tests.helpers import TINY_ACT

ENV = "pybullet:pick_cube"
FAILBENCH = [str(Path(sys.executable).with_name("failbench"))]


def _collect_command(out: Path, *args: str) -> list[str]:
    return [*FAILBENCH, "collect", "--env", ENV, "--out", str(out), *args]


def _run(command: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "COLUMNS": "200"})


def test_collect_act_checkpoint_with_injections(tmp_path):
    checkpoint = tmp_path / "act"
    train_policy("lerobot-act", ENV, checkpoint, demos=2, steps=2, batch_size=8, overrides=TINY_ACT)
    out = tmp_path / "store"
    done = _run(_collect_command(out, "--policy", f"lerobot-act:{checkpoint}", "--episodes", "2",
                                 "--inject", "none,freeze:onset=3", "--workers", "2"))
    assert done.returncode == 0, done.stderr + done.stdout
    assert "4 written now" in done.stdout and "0 errored" in done.stdout
    rollouts = RolloutStore(out).read()
    assert sorted(r.episode_id for r in rollouts) == sorted(
        f"{ENV}/lerobot-act:act/{mode}/seed-{seed}" for mode in ("none", "freeze:onset=3") for seed in (0, 1))
    for rollout in rollouts:
        assert rollout.policy == "lerobot-act:act" and rollout.exec_horizon == 1  # temporal ensembling: every step
        assert rollout.meta["embedding_rate"]["state_emb"].startswith("per step") and rollout.meta["checkpoint_sha256"]
        assert rollout.state_emb.shape == (rollout.length, 32) and rollout.obs_state.shape == (rollout.length, 35)
        assert rollout.sampled_chunks is None and rollout.meta["checkpoint"] == str(checkpoint)
    frozen = rollouts.filter(failure_mode="freeze")
    assert len(frozen) == 2 and all(r.failure_onset == 3 for r in frozen)


def test_a_source_is_not_resumed_by_another_network_or_embedding_rate(tmp_path):
    """Under one name, chunked ACT or a checkpoint retrained in place would resume the source with episodes
    of another kind: the episode key cannot tell them apart, the stored meta can."""
    checkpoint = tmp_path / "act"
    train_policy("lerobot-act", ENV, checkpoint, demos=2, steps=2, batch_size=8, overrides=TINY_ACT)
    out = tmp_path / "store"
    source = ("--policy", f"lerobot-act:{checkpoint}", "--name", "act", "--workers", "1")
    assert _run(_collect_command(out, *source, "--episodes", "1")).returncode == 0
    chunked = _run(_collect_command(out, *source, "--episodes", "2", "--option", "temporal_ensemble_coeff=null"))
    assert chunked.returncode == 2 and "embedding rate" in chunked.stdout and "per call" in chunked.stdout, \
        chunked.stdout + chunked.stderr
    (checkpoint / "retrained.txt").write_text("another network")
    retrained = _run(_collect_command(out, *source, "--episodes", "2"))
    assert retrained.returncode == 2 and "came from checkpoint" in retrained.stdout, retrained.stdout
    assert [info.episode_id for info in RolloutStore(out).infos()] == [f"{ENV}/act/none/seed-0"]


def test_kill_9_then_resume_gives_every_episode_once(tmp_path):
    out = tmp_path / "store"
    command = _collect_command(out, "--policy", "scripted", "--option", "noise=0.6", "--episodes", "60",
                               "--workers", "2")
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        episodes = out / "episodes"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(episodes.glob("*.parquet"))) < 5:
            time.sleep(0.02)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the orphaned workers of the killed collector
    before = {path.name: path.stat().st_mtime_ns for path in episodes.glob("*.parquet")}
    assert 5 <= len(before) < 60, "the collector should have been killed mid-run"
    resumed = _run(command)
    assert resumed.returncode == 0, resumed.stderr + resumed.stdout
    assert f"{len(before)} already in" in resumed.stdout and f"{60 - len(before)} written now" in resumed.stdout
    store = RolloutStore(out)
    expected = [job.episode_id for job in plan(ENV, PolicyRef("scripted", options=(("noise", 0.6),)), episodes=60)]
    assert sorted(info.episode_id for info in store.infos()) == sorted(expected)
    assert all((episodes / name).stat().st_mtime_ns == mtime for name, mtime in before.items())
    assert all(rollout.length == 50 for rollout in store.read())  # whole episodes only


def test_errors_are_summarised_and_nothing_is_stored(tmp_path):
    out = tmp_path / "store"
    done = _run(_collect_command(out, "--policy", "lerobot-act", "--option", "checkpoint=\"/nonexistent\"",
                                 "--episodes", "2", "--workers", "1"))
    assert done.returncode == 1
    assert "2 of 2 episodes errored (2 exception)" in done.stdout and "nonexistent" in done.stdout
    assert len(RolloutStore(out)) == 0


def test_ray_executor_matches_local_workers(tmp_path):
    ray = pytest.importorskip("ray")
    policy = PolicyRef("scripted", options=(("noise", 0.2),))
    local = collect(ENV, policy, tmp_path / "local", episodes=3, inject=["none", "knock"], workers=2)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = collect(ENV, policy, tmp_path / "ray", episodes=3, inject=["none", "knock"], workers=2,
                         executor="ray")
    finally:
        ray.shutdown()
    assert remote.errors.errored == 0 and remote.written == local.written == 6
    for a, b in zip(RolloutStore(tmp_path / "local").read(), RolloutStore(tmp_path / "ray").read()):
        assert a.episode_id == b.episode_id and np.array_equal(a.actions, b.actions)
        assert np.array_equal(a.state_emb, b.state_emb) and a.failure_mode == b.failure_mode


def test_full_length_runs_to_the_step_limit_and_labels_success_at_any_step(tmp_path):
    ended, full = tmp_path / "ended", tmp_path / "full"
    for out, extra in ((ended, ()), (full, ("--full-length",))):
        done = _run(_collect_command(out, "--policy", "scripted", "--episodes", "3", "--workers", "1", *extra))
        assert done.returncode == 0, done.stdout + done.stderr
    ended_set, full_set = RolloutStore(ended).read(), RolloutStore(full).read()
    assert all(ended_set.filter(success=True).lengths() < 50)
    assert list(full_set.lengths()) == [50, 50, 50]
    assert [info.success for info in full_set.infos] == [info.success for info in ended_set.infos] == [True] * 3
    assert {info.meta["env_options"]["terminate_on_success"] for info in full_set.infos} == {False}


def test_a_source_is_not_resumed_with_other_env_options(tmp_path):
    out = tmp_path / "store"
    collect(ENV, PolicyRef("scripted"), out, episodes=1, workers=1)  # API defaults: episodes end at success
    same = _run(_collect_command(out, "--policy", "scripted", "--episodes", "2", "--workers", "1"))
    assert same.returncode == 0 and "1 already in" in same.stdout, same.stdout
    other = _run(_collect_command(out, "--policy", "scripted", "--episodes", "3", "--workers", "1", "--full-length"))
    assert other.returncode == 2
    assert "collected with env options" in other.stdout and "terminate_on_success" in other.stdout
    assert len(RolloutStore(out)) == 2


def test_max_steps_sets_the_horizon_and_a_source_keeps_its_own(tmp_path):
    out = tmp_path / "store"
    long = _run(_collect_command(out, "--policy", "scripted", "--episodes", "2", "--workers", "1", "--full-length",
                                 "--max-steps", "70"))
    assert long.returncode == 0, long.stdout + long.stderr
    assert list(RolloutStore(out).read().lengths()) == [70, 70]  # past the task's own 50
    other = _run(_collect_command(out, "--policy", "scripted", "--episodes", "3", "--workers", "1", "--full-length"))
    assert other.returncode == 2 and "max_steps" in other.stdout  # no mixing of horizons in one source
    assert len(RolloutStore(out)) == 2
