"""The quickstart behind `failbench demo` (the README's main command).

For now it runs the longest path that works end to end without simulators:
synthetic rollouts from two sources are appended to a RolloutStore (resuming
if the store already holds some), summarised, exported to a LeRobotDataset
v3.0, imported back, and checked to be identical. Then the Tri-Info signals
are computed per source on a VAE projection fitted to that source, z-scored
with the source's statistics, and plotted: the pooled correlation of the
eight metrics and the triplet's traces for successes against failures.
Finally an in-domain mini-evaluation: per source, a seeded stratified split
into train / calibration / test, the ``tri-info`` detector (PCA projection,
hidden 32, for speed), the functional conformal threshold at α = 0.1, and
the shared metrics (AUC, balanced accuracy versus progress, first-alarm
statistics, diagnosis accuracy on the labelled modes).
Later capabilities extend it with real policies, simulators and a leaderboard.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from harness import make_detector
from harness.data import STEP_FIELDS, RolloutSet, RolloutStore
from harness.data.lerobot_format import export_lerobot, import_lerobot
from harness.data.summary import SourceSummary, summarize
from harness.data.synthetic import make_synthetic_rollouts
from harness.eval import evaluate
from harness.info import METRICS, TRIPLET, metric_correlation, per_policy_normalised_metrics
from harness.plots import plot_balanced_accuracy, plot_metric_correlation, plot_signal_traces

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
    figures: list[Path]
    evaluations: list[dict[str, object]]


def _quiet(items: Iterable[_Item], description: str) -> Iterable[_Item]:
    return items


def run_demo(out: str | Path, *, episodes_per_source: int = 80, seed: int = 0,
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
    figures = plot_signals(stored, out / "figures", seed=seed, progress=progress)
    evaluations = evaluate_in_domain(stored, seed=seed, progress=progress)
    figures.append(plot_balanced_accuracy(evaluations, out / "figures" / "ba_vs_progress.png"))
    return DemoResult(store=store.path, lerobot_dataset=dataset_dir, episodes=len(stored), appended=len(pending),
                      summaries=summarize(stored), round_trip_ok=same_rollouts(smooth, imported), figures=figures,
                      evaluations=evaluations)


def evaluate_in_domain(rollouts: RolloutSet, *, seed: int = 0, alpha: float = 0.1,
                       progress: Progress = _quiet) -> list[dict[str, object]]:
    """Per policy: split, fit tri-info, calibrate the conformal threshold on calibration successes, evaluate."""
    rows = []
    for policy in progress(sorted({info.policy for info in rollouts.infos}), "tri-info, in-domain"):
        train, calibration, test = rollouts.filter(policy=policy).load().split((0.5, 0.25, 0.25), seed=seed)
        detector = make_detector("tri-info", projection="pca", hidden_size=32, epochs=30)
        detector.fit(train, seed=seed).calibrate(calibration, alpha=alpha)
        result = evaluate(detector.score(test), test.labels(), detector.cp_, seed=seed)
        failures = test.failures()
        diagnoses = detector.diagnose(failures)
        accuracy = float(np.mean([d.mode == r.failure_mode for d, r in zip(diagnoses, failures)]))
        rows.append({"policy": policy, "test episodes": len(test), **result.as_dict(),
                     "diagnosis accuracy": accuracy})
    return rows


def plot_signals(rollouts: RolloutSet, folder: Path, *, seed: int = 0, progress: Progress = _quiet) -> list[Path]:
    """Per policy: fit a VAE projection, compute all eight metrics, z-score them; then plot."""
    signals, labels = per_policy_normalised_metrics(
        rollouts, projection="vae", epochs=10, seed=seed,
        progress=lambda policies: progress(policies, "Tri-Info signals per policy"))
    triplet = [METRICS.index(m) for m in TRIPLET]
    return [
        plot_metric_correlation(metric_correlation(signals), METRICS, folder / "metric_correlation.png"),
        plot_signal_traces([s[:, triplet] for s in signals], labels, TRIPLET,
                           folder / "triplet_by_outcome.png"),
    ]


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
