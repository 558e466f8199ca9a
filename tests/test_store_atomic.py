"""A writer killed mid-append leaves a readable store with no partial episode."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from harness.data import RolloutStore

WRITER = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    import pyarrow.parquet as pq
    from harness.data import Rollout, RolloutStore

    store_path, kill_at, episodes, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    store = RolloutStore(store_path, create=True)
    real_write, real_link = pq.write_table, os.link

    def write_half_then_die(table, where, **kwargs):
        real_write(table.slice(0, table.num_rows // 2), where, **kwargs)
        where.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    def die_before_link(src, dst):
        os.kill(os.getpid(), signal.SIGKILL)

    for i in range(episodes):
        if f"ep-{i:03d}" in store:  # resume: a restarted writer skips what is stored
            continue
        if i == 2 and kill_at == "during-write":
            pq.write_table = write_half_then_die
        if i == 2 and kill_at == "before-link":
            os.link = die_before_link
        rng = np.random.default_rng(i)
        store.append(Rollout(
            episode_id=f"ep-{i:03d}", policy="p", env="sim:t", task="t", domain="sim/test", seed=i,
            success=bool(i % 2), actions=rng.normal(size=(steps, 7)), state_emb=rng.normal(size=(steps, 256)),
            action_emb=rng.normal(size=(steps, 256))))
        print(i, flush=True)
""")


def _start_writer(tmp_path, kill_at: str, episodes: int, steps: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path / "store"), kill_at, str(episodes),
                             str(steps)], stdout=subprocess.PIPE, text=True)


def _assert_store_whole(path) -> RolloutStore:
    store = RolloutStore(path)
    for rollout in store.read():  # every listed episode loads and validates completely
        assert rollout.length == len(rollout.state_emb) == len(rollout.action_emb)
        rng = np.random.default_rng(int(rollout.episode_id.split("-")[1]))
        np.testing.assert_array_equal(rollout.actions, rng.normal(size=rollout.actions.shape))
    return store


@pytest.mark.parametrize("kill_at", ["during-write", "before-link"])
def test_kill_at_the_worst_moment_leaves_only_whole_episodes(tmp_path, kill_at):
    writer = _start_writer(tmp_path, kill_at, episodes=5, steps=200)
    writer.wait(timeout=60)
    assert writer.returncode == -signal.SIGKILL
    store = _assert_store_whole(tmp_path / "store")
    assert store.read().episode_ids == ["ep-000", "ep-001"]
    leftovers = list((tmp_path / "store" / "episodes").glob(".*.tmp"))
    assert len(leftovers) == 1  # the killed write's temporary, which readers ignore
    store.append(_assert_store_whole(tmp_path / "store").load("ep-000").replace(episode_id="ep-002"))
    assert len(store) == 3  # the store keeps working after the crash


def test_kill_at_random_moments_never_exposes_a_partial_episode(tmp_path):
    stored = 0
    for attempt in range(3):
        writer = _start_writer(tmp_path, "never", episodes=1000, steps=2000)
        first = writer.stdout.readline()
        assert first.strip().isdigit()
        time.sleep(0.05 + 0.13 * attempt)
        writer.send_signal(signal.SIGKILL)
        writer.wait(timeout=30)
        count = len(_assert_store_whole(tmp_path / "store"))
        assert count > stored  # each restart resumed and added whole episodes
        stored = count
