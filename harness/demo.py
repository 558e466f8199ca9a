"""The quickstart behind `failbench demo` (the README's main command): the whole benchmark, in miniature.

On Meta-World's ``sweep-into`` task (120 steps), a source whose privileged-state ceiling is high, it

1. trains a tiny LeRobot ACT from scripted demonstrations (``train-policy``),
2. collects rollouts of the scripted expert at two action-noise levels (natural failures only: about half
   of them fail at noise 1.0, two thirds at 1.3) and of the ACT (``collect``),
3. checks the LeRobot round trip of the ACT rollouts (store → LeRobotDataset v3.0 → store),
4. runs a mini protocol matrix, ``tri-info`` and six baselines with the ``oracle`` ceiling and the
   ``chance`` floor, under an in-domain protocol and a cross-model one (trained on the noise-1.0 expert,
   tested on the noise-1.3 one) (``run``),
5. writes the report and publishes a leaderboard page, with a gallery of diagnosed rollouts (``report``,
   ``publish``, ``dashboard``).

The source is chosen so that there is something to find: on its in-domain protocol the oracle reaches
AUC ≈ 1 and the detectors' intervals separate (the noisy expert's embedding is the raw state, so the
state-reading baselines come close to the ceiling while the action monitors stay near chance). It is still
a miniature: one seed, about 40 in-domain test rollouts, one task; it shows the workflow, it is not a result.

Every stage resumes: a second run finds the checkpoint, the stored episodes and the finished cells and redoes
nothing but the report. The sizes are chosen to finish within three minutes on two cores (155 s measured);
the matrix written to ``OUT/matrix.toml`` is a starting point for real runs.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

ENV = "metaworld:sweep-into-v3"
STEPS = 120
TINY_ACT = {"dim_model": 64, "dim_feedforward": 256, "n_heads": 4, "n_encoder_layers": 2, "n_decoder_layers": 1,
            "chunk_size": 10, "n_action_steps": 5}
DEMOS, TRAIN_STEPS = 20, 200
#: Episodes run to the step limit, success at any step (``--full-length``): every rollout has the same
#: length, so none is cut before the windowed detectors' first full window (t = W − 1) and length leaks no label.
FULL_LENGTH = {"terminate_on_success": False}
#: The expert's action noise on the source side and on the cross-model target: it succeeds about half the
#: time at 1.0 and about a third at 1.3.
NOISE, NOISIER = 1.0, 1.3
#: (policy key, natural episodes); the tiny ACT succeeds in a few episodes at this budget (it is collected to
#: show a learned policy's embeddings and the LeRobot round trip).
COLLECTIONS = (("scripted", 200), ("noisier", 60), ("act", 20))
#: The cross-model protocol's name (the gallery draws its rollouts).
CROSS_MODEL = f"scripted {NOISE} -> {NOISIER}"
#: What the closing lines say, so that nobody cites the quickstart as a result.
MINIATURE = ("a miniature: one seed and about 40 in-domain test rollouts on one Meta-World task, to show the "
             "workflow; the benchmark's results are the suites under leaderboards/")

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
name = "{cross_model}"
kind = "cross-model"
store = "main"
source = {{ policy = "{scripted}" }}
target = {{ policy = "{noisier}" }}

[[detectors]]
id = "tri-info"
params = {{ projection = "pca", window = 20, hidden_size = 32, epochs = 20 }}

[[detectors]]
id = "var"
params = {{ window = 20, hidden_size = 32, epochs = 20 }}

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
params = {{ epochs = 20 }}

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
    #: The ranking per protocol kind (:meth:`harness.leaderboard.views.Views.ranking`): AUC [95%], references last.
    ranking: pd.DataFrame
    leaderboard: Path
    gallery: Path


def run_demo(out: str | Path, *, seed: int = 0, progress: StageProgress = _quiet) -> DemoResult:
    """Train, collect, run, report and publish under ``out``; safe to run again (every stage resumes)."""
    from harness.collect.collector import PolicyRef, collect
    from harness.collect.pool import EpisodePool
    from harness.data import RolloutStore
    from harness.leaderboard import publish
    from harness.protocols import load_matrix, run_matrix
    from harness.report.dashboard import write_gallery

    out = Path(out)
    checkpoint = out / "checkpoints" / "act-sweep-into"
    if not checkpoint.exists():
        from harness import train_policy

        train_policy("lerobot-act", ENV, checkpoint, demos=DEMOS, steps=TRAIN_STEPS, seed=seed, overrides=TINY_ACT,
                     progress=lambda stage, done, total, loss: progress(f"ACT: {stage}", done, total))
    store = RolloutStore(out / "store", create=True)
    policies = {"scripted": PolicyRef("scripted", options=(("noise", NOISE),)),
                "noisier": PolicyRef("scripted", options=(("noise", NOISIER),)),
                "act": PolicyRef("lerobot-act", str(checkpoint.resolve()))}
    collected = {}
    with EpisodePool(workers=2) as pool:  # one pool: its workers keep the environment between sources
        for key, episodes in COLLECTIONS:
            policy = policies[key]
            collected[policy.name] = collect(ENV, policy, store, episodes=episodes, seed=seed,
                                             env_options=FULL_LENGTH, max_steps=STEPS, pool=pool,
                                             progress=lambda p, key=key: progress(f"collect {key}", p.done, p.total))
    round_trip_ok = _lerobot_round_trip(store, policies["act"].name, out / "lerobot")
    matrix_path = out / "matrix.toml"
    matrix_path.write_text(MATRIX.format(scripted=policies["scripted"].name, noisier=policies["noisier"].name,
                                         cross_model=CROSS_MODEL))
    run_dir = out / "run"
    summary = run_matrix(load_matrix(matrix_path), run_dir, workers=2,
                         progress=lambda done, total, result: progress("matrix cells", done, total))
    progress("report and leaderboard", 0, None)
    notes = out / "quickstart.md"
    notes.write_text(f"**This board is {MINIATURE}.**\n")
    published = publish(run_dir, out / "leaderboard", name="quickstart", notes=notes)
    gallery, _ = write_gallery(run_dir, out / "leaderboard" / "dashboards", count=6, detector="tri-info",
                               protocol=CROSS_MODEL, seed=seed)
    counts = {**summary.counts, "already finished": summary.skipped}
    return DemoResult(out, checkpoint, store.path, collected, round_trip_ok, run_dir, counts,
                      published.views.ranking(), out / "leaderboard" / "index.html", gallery)


def _lerobot_round_trip(store: Any, policy: str, folder: Path) -> bool:
    """Export one policy's rollouts as a LeRobotDataset v3.0, import it back, compare."""
    from harness.data import same_rollouts
    from harness.data.lerobot_format import export_lerobot, import_lerobot

    rollouts = store.read(policy=policy).load()
    shutil.rmtree(folder, ignore_errors=True)
    export_lerobot(rollouts, folder, repo_id="failbench/quickstart-act")
    return same_rollouts(rollouts, import_lerobot(folder))
