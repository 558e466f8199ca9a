"""The quickstart behind `failbench demo` (the README's main command).

For now it runs the longest path that works end to end without simulators:
synthetic rollouts from two sources are appended to a RolloutStore (resuming
if the store already holds some), summarised, exported to a LeRobotDataset
v3.0, imported back, and checked to be identical. Later capabilities extend it
with real policies, simulators and a leaderboard.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from harness.data import STEP_FIELDS, RolloutSet, RolloutStore
from harness.data.lerobot_format import export_lerobot, import_lerobot
from harness.data.summary import SourceSummary, summarize
from harness.data.synthetic import make_synthetic_rollouts

_Item = TypeVar("_Item")
Progress = Callable[[Iterable[_Item], str], Iterable[_Item]]


@dataclass(frozen=True)
class DemoResult:
    store: Path
    lerobot_dataset: Path
    episodes: int
    appended: int
    summaries: list[SourceSummary]
    round_trip_ok: bool


def _quiet(items: Iterable[_Item], description: str) -> Iterable[_Item]:
    return items


def run_demo(out: str | Path, *, episodes_per_source: int = 30, seed: int = 0,
             progress: Progress = _quiet) -> DemoResult:
    """Build, export and re-import a small store under ``out``; safe to run again (it resumes)."""
    out = Path(out)
    store = RolloutStore(out / "store", create=True)
    sources = [
        make_synthetic_rollouts(episodes_per_source, seed=seed, policy="synthetic-smooth", domain="sim/synthetic",
                                failure_rate=0.3, id_prefix="smooth"),
        make_synthetic_rollouts(episodes_per_source, seed=seed + 1, policy="synthetic-jerky", domain="real",
                                failure_rate=0.5, action_emb_dim=8, id_prefix="jerky"),
    ]
    pending = [rollout for source in sources for rollout in source if rollout.episode_id not in store]
    for rollout in progress(pending, "writing rollouts"):
        store.append(rollout)
    stored = store.read()
    dataset_dir = out / "lerobot" / "synthetic-smooth"
    shutil.rmtree(dataset_dir, ignore_errors=True)
    smooth = stored.filter(policy="synthetic-smooth")
    export_lerobot(smooth, dataset_dir, repo_id="failbench/synthetic-smooth",
                   progress=lambda items: progress(items, "exporting to LeRobot"))
    imported = import_lerobot(dataset_dir, progress=lambda items: progress(items, "importing from LeRobot"))
    return DemoResult(store=store.path, lerobot_dataset=dataset_dir, episodes=len(stored), appended=len(pending),
                      summaries=summarize(stored), round_trip_ok=same_rollouts(smooth, imported))


def same_rollouts(a: RolloutSet, b: RolloutSet) -> bool:
    """Whether two sets hold the same episodes with equal headers and float32-equal arrays."""
    if a.episode_ids != b.episode_ids:
        return False
    for left, right in zip(a, b):
        if left.info() != right.info():
            return False
        for name in STEP_FIELDS:
            x, y = getattr(left, name), getattr(right, name)
            if (x is None) != (y is None) or (x is not None and not np.array_equal(
                    x.astype(np.float32), y.astype(np.float32))):
                return False
    return True
