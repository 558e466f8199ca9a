"""The quickstart behind `failbench demo` (the README's main command): the whole benchmark, in miniature.

On PyBullet's pick-cube task it

1. trains a tiny LeRobot ACT from scripted demonstrations (``train-policy``),
2. collects rollouts of that ACT and of the scripted expert at two action-noise
   levels, with natural failures plus injected freeze, drift and drop (``collect``),
3. checks the LeRobot round trip of the ACT rollouts (store → LeRobotDataset v3.0 → store),
4. runs a mini protocol matrix, ``tri-info`` plus three baselines under an
   in-domain protocol and a cross-model one (trained on the less noisy expert,
   tested on the noisier one) (``run``); the ACT, which fails every episode at
   this training budget, has no successes to calibrate or score on,
5. writes the report and publishes a leaderboard page, with a gallery of
   diagnosed rollouts (``report``, ``publish``, ``dashboard``).

Every stage resumes: a second run finds the checkpoint, the stored episodes
and the finished cells and redoes nothing but the report. The sizes are
chosen to finish in a few minutes on two cores; the matrix written to
``OUT/matrix.toml`` is a starting point for real runs.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

ENV = "pybullet:pick_cube"
TINY_ACT = {"dim_model": 64, "dim_feedforward": 256, "n_heads": 4, "n_encoder_layers": 2, "n_decoder_layers": 1,
            "chunk_size": 10, "n_action_steps": 5}
DEMOS, TRAIN_STEPS = 20, 600
#: Episodes run to the task's step limit, success at any step (``--full-length``): every rollout has the same
#: length, so none is cut before the windowed detectors' first full window (t = W − 1) and length leaks no label.
FULL_LENGTH = {"terminate_on_success": False}
INJECTIONS = ("none", "freeze", "drift:magnitude=0.3", "drop")
#: (policy key, episodes per injection mode, injection modes): about 60% and 35% success for the scripted
#: expert with action noise 0.1 and 0.2; the tiny ACT is undertrained at this budget and fails every episode
#: (it is collected to show a learned policy's embeddings and the LeRobot round trip).
COLLECTIONS = (("scripted-0.1", 20, INJECTIONS), ("scripted-0.2", 15, INJECTIONS), ("act", 15, ("none", "freeze")))

MATRIX = """# The quickstart's protocol matrix (written by `failbench demo`); edit it and run `failbench run`.
name = "quickstart"
seeds = [0]
alphas = [0.2, 0.3]

[stores]
main = "store"

[[protocols]]
name = "in-domain (scripted)"
kind = "in-domain"
store = "main"
source = {{ policy = "{scripted}" }}

[[protocols]]
name = "scripted 0.1 -> 0.2"
kind = "cross-model"
store = "main"
source = {{ policy = "{scripted}" }}
target = {{ policy = "{noisier}" }}

[[detectors]]
id = "tri-info"
params = {{ projection = "pca", window = 20, hidden_size = 32, epochs = 30 }}

[[detectors]]
id = "var"
params = {{ window = 20, hidden_size = 32, epochs = 30 }}

[[detectors]]
id = "safe-mlp"
params = {{ epochs = 30 }}

[[detectors]]
id = "fail-detect"

# Training-free monitors of the executed actions: rows any learned detector must beat.
[[detectors]]
id = "action-reversal"

[[detectors]]
id = "action-jerk"

[[detectors]]
id = "action-stall"

# The ceiling (privileged state, not deployable) and the floor (no information) of every protocol.
[[detectors]]
id = "oracle"
params = {{ epochs = 30 }}

[[detectors]]
id = "chance"
"""

#: ``stage(name, done, total)``: called as each stage advances (total None while unknown).
StageProgress = Callable[[str, int, "int | None"], None]


def _quiet(stage: str, done: int, total: int | None) -> None:
    return None


@dataclass(frozen=True)
class DemoResult:
    out: Path
    checkpoint: Path
    store: Path
    collected: dict[str, Any]
    round_trip_ok: bool
    run_dir: Path
    cells: dict[str, int]
    auc: pd.DataFrame
    leaderboard: Path
    gallery: Path


def run_demo(out: str | Path, *, seed: int = 0, progress: StageProgress = _quiet) -> DemoResult:
    """Train, collect, run, report and publish under ``out``; safe to run again (every stage resumes)."""
    from harness.collect.collector import PolicyRef, collect
    from harness.data import RolloutStore
    from harness.leaderboard import publish
    from harness.protocols import load_matrix, run_matrix
    from harness.report.dashboard import write_gallery

    out = Path(out)
    checkpoint = out / "checkpoints" / "act-pick"
    if not checkpoint.exists():
        from harness import train_policy

        train_policy("lerobot-act", ENV, checkpoint, demos=DEMOS, steps=TRAIN_STEPS, seed=seed, overrides=TINY_ACT,
                     progress=lambda stage, done, total, loss: progress(f"ACT: {stage}", done, total))
    store = RolloutStore(out / "store", create=True)
    policies = {"scripted-0.1": PolicyRef("scripted", options=(("noise", 0.1),)),
                "scripted-0.2": PolicyRef("scripted", options=(("noise", 0.2),)),
                "act": PolicyRef("lerobot-act", str(checkpoint.resolve()))}
    collected = {}
    for key, episodes, modes in COLLECTIONS:
        policy = policies[key]
        collected[policy.name] = collect(ENV, policy, store, episodes=episodes, inject=modes, seed=seed, workers=2,
                                         env_options=FULL_LENGTH,
                                         progress=lambda p, key=key: progress(f"collect {key}", p.done, p.total))
    round_trip_ok = _lerobot_round_trip(store, policies["act"].name, out / "lerobot")
    matrix_path = out / "matrix.toml"
    matrix_path.write_text(MATRIX.format(scripted=policies["scripted-0.1"].name,
                                         noisier=policies["scripted-0.2"].name))
    run_dir = out / "run"
    summary = run_matrix(load_matrix(matrix_path), run_dir, workers=2,
                         progress=lambda done, total, result: progress("matrix cells", done, total))
    progress("report and leaderboard", 0, None)
    published = publish(run_dir, out / "leaderboard", name="quickstart")
    gallery, _ = write_gallery(run_dir, out / "leaderboard" / "dashboards", count=6, detector="tri-info",
                               protocol="scripted 0.1 -> 0.2", seed=seed)
    counts = {**summary.counts, "already finished": summary.skipped}
    return DemoResult(out, checkpoint, store.path, collected, round_trip_ok, run_dir, counts,
                      published.views.auc(), out / "leaderboard" / "index.html", gallery)


def _lerobot_round_trip(store: Any, policy: str, folder: Path) -> bool:
    """Export one policy's rollouts as a LeRobotDataset v3.0, import it back, compare."""
    from harness.data import same_rollouts
    from harness.data.lerobot_format import export_lerobot, import_lerobot

    rollouts = store.read(policy=policy).load()
    shutil.rmtree(folder, ignore_errors=True)
    export_lerobot(rollouts, folder, repo_id="failbench/quickstart-act")
    return same_rollouts(rollouts, import_lerobot(folder))
