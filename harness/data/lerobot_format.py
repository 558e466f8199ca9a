"""Export rollouts to a LeRobotDataset v3.0 on disk, and import such a dataset back (lerobot 0.4.4).

This is the door through which real-robot rollouts enter failbench. Feature mapping:

=====================  ==================================  ===========================
failbench field        LeRobot feature                     dtype, shape
=====================  ==================================  ===========================
``actions``            ``action``                          float32 (A,)
``obs_state``          ``observation.state``               float32 (K,)
``state_emb``          ``failbench.state_emb``             float32 (Ds,)
``action_emb``         ``failbench.action_emb``            float32 (Da,)
``latent``             ``failbench.latent``                float32 (D,)
``sampled_chunks``     ``failbench.sampled_chunks``        float32 (N·H·A,), flattened
``success``            ``failbench.success``               bool (1,), on every frame
``task``               the frame's task string (LeRobot's per-episode tasks)
=====================  ==================================  ===========================

Episode facts with no LeRobot counterpart (episode id, policy, env, domain,
seed, failure mode and onset, exec horizon, meta, chunk shape) go to the
sidecar ``meta/failbench.json``. A dataset without the sidecar imports too:
episode ids become ``<repo_id>/<episode_index>``, the domain defaults to
``real``, feature names can be remapped, and success may come from LeRobot's
conventional ``next.success`` (an episode succeeds if any frame says so).
Arrays are written as float32, LeRobot's dtype for vectors.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from harness.data.errors import MissingFieldError, RolloutValidationError, StoreError
from harness.data.rollout import Rollout
from harness.data.rolloutset import RolloutSet

SIDECAR = "meta/failbench.json"
FEATURE_OF_FIELD: dict[str, str] = {
    "actions": "action",
    "obs_state": "observation.state",
    "state_emb": "failbench.state_emb",
    "action_emb": "failbench.action_emb",
    "latent": "failbench.latent",
    "sampled_chunks": "failbench.sampled_chunks",
}
SUCCESS_FEATURE = "failbench.success"
FALLBACK_SUCCESS_FEATURE = "next.success"

_Item = TypeVar("_Item")
Progress = Callable[[Iterable[_Item]], Iterable[_Item]]


def _no_progress(items: Iterable[_Item]) -> Iterable[_Item]:
    return items


def export_lerobot(rollouts: RolloutSet, out: str | os.PathLike[str], *, repo_id: str = "failbench/rollouts",
                   fps: int = 20, progress: Progress = _no_progress) -> Path:
    """Write ``rollouts`` as a LeRobotDataset v3.0 at ``out`` (which must not exist) and return the path.

    The dataset is built in a temporary sibling folder and renamed into
    place, so an interrupted export leaves nothing at ``out``.
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: already exists; choose a new folder for the LeRobot dataset")
    if len(rollouts) == 0:
        raise ValueError("cannot export an empty RolloutSet")
    fields = _consistent_fields(rollouts)
    staging = out.with_name(f".{out.name}.{uuid.uuid4().hex}.partial")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with warnings.catch_warnings():
            # lerobot's per-episode statistics cast the bool success feature, warning each time
            warnings.filterwarnings("ignore", message="Converting input from bool", category=RuntimeWarning)
            _write_dataset(rollouts, fields, staging, repo_id=repo_id, fps=fps, progress=progress)
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


def _write_dataset(rollouts: RolloutSet, fields: dict[str, tuple[int, ...]], root: Path, *, repo_id: str,
                   fps: int, progress: Progress) -> None:
    features = {FEATURE_OF_FIELD[name]: {"dtype": "float32", "shape": (int(np.prod(shape)),), "names": None}
                for name, shape in fields.items()}
    features[SUCCESS_FEATURE] = {"dtype": "bool", "shape": (1,), "names": None}
    sidecar: dict[str, Any] = {"schema_version": 1, "shapes": {k: list(v) for k, v in fields.items()},
                               "episodes": {}}

    def episodes() -> Iterator[LeRobotEpisode]:
        for index, rollout in enumerate(progress(rollouts)):
            columns = {FEATURE_OF_FIELD[name]: np.asarray(getattr(rollout, name), np.float32).reshape(
                rollout.length, -1) for name in fields}
            columns[SUCCESS_FEATURE] = np.full((rollout.length, 1), rollout.success)
            header = rollout.info().to_json()
            sidecar["episodes"][str(index)] = {k: v for k, v in header.items() if k not in ("length", "shapes")}
            yield LeRobotEpisode(rollout.task, columns)

    write_lerobot_episodes(episodes(), features, root, repo_id=repo_id, fps=fps)
    (root / SIDECAR).write_text(json.dumps(sidecar, indent=1))


@dataclass(frozen=True)
class LeRobotEpisode:
    """One episode to write: its task string and one array per feature, time first (``columns[name][t]``)."""

    task: str
    columns: dict[str, np.ndarray]


def write_lerobot_episodes(episodes: Iterable[LeRobotEpisode], features: dict[str, dict[str, Any]],
                           root: Path, *, repo_id: str, fps: int) -> None:
    """Write ``episodes`` as a new LeRobotDataset v3.0 at ``root`` (images as PNG frames, no videos).

    ``features`` is LeRobot's feature spec (``{"action": {"dtype": "float32",
    "shape": (4,), "names": None}, ...}``); every episode must have a column
    for each feature. Shared by :func:`export_lerobot` and the policy
    plugins' demonstration recorder.
    """
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()
    dataset = LeRobotDataset.create(repo_id, fps, features, root=root, use_videos=False)
    for index, episode in enumerate(episodes):
        missing = sorted(set(features) - set(episode.columns))
        if missing:
            raise ValueError(f"{root}: episode {index} has no column for feature(s) {missing}")
        length = len(next(iter(episode.columns.values())))
        for t in range(length):
            frame = {feature: episode.columns[feature][t] for feature in features}
            frame["task"] = episode.task
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()


def import_lerobot(root: str | os.PathLike[str], *, repo_id: str | None = None, policy: str = "lerobot",
                   env: str | None = None, domain: str = "real",
                   feature_names: dict[str, str] | None = None,
                   progress: Progress = _no_progress) -> RolloutSet:
    """Read a LeRobotDataset v3.0 folder into an in-memory :class:`RolloutSet`.

    ``feature_names`` remaps failbench fields to the dataset's features, for
    example ``{"state_emb": "observation.embedding"}``. ``policy``, ``env``
    and ``domain`` apply to episodes the sidecar does not describe.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise StoreError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    repo_id = repo_id or root.name
    dataset = LeRobotDataset(repo_id, root=root)
    names = {**FEATURE_OF_FIELD, **(feature_names or {})}
    sidecar = json.loads((root / SIDECAR).read_text()) if (root / SIDECAR).exists() else {"episodes": {}}
    shapes = {name: tuple(shape) for name, shape in sidecar.get("shapes", {}).items()}
    table = dataset.hf_dataset.with_format("arrow")[:]
    available = set(dataset.meta.features)
    for name in ("actions", "state_emb", "action_emb"):
        if names[name] not in available:
            raise MissingFieldError(f"has no feature {names[name]!r} (failbench field {name!r}); features are "
                                    f"{sorted(available)}; map one with feature_names", field=name,
                                    source=str(root))
    success_feature = next((f for f in (SUCCESS_FEATURE, FALLBACK_SUCCESS_FEATURE) if f in available), None)
    if success_feature is None:
        raise MissingFieldError(f"has neither {SUCCESS_FEATURE!r} nor {FALLBACK_SUCCESS_FEATURE!r}; episode "
                                "success is needed", field="success", source=str(root))
    episode_index = table.column("episode_index").to_numpy()
    task_index = table.column("task_index").to_numpy()
    task_names = {int(i): str(task) for task, i in zip(dataset.meta.tasks.index, dataset.meta.tasks["task_index"])}
    rollouts = []
    for episode in progress(np.unique(episode_index)):
        rows = np.flatnonzero(episode_index == episode)
        header = sidecar["episodes"].get(str(int(episode)), {})
        arrays = {}
        for name, feature in names.items():
            if feature not in available:
                continue
            values = _column(table, feature, rows)
            arrays[name] = values.reshape((len(rows), *shapes[name])) if name in shapes else values
        defaults = {
            "episode_id": f"{repo_id}/{int(episode)}", "policy": policy, "env": env or f"lerobot:{repo_id}",
            "task": task_names.get(int(task_index[rows[0]]), ""), "domain": domain, "seed": int(episode),
            "success": bool(_column(table, success_feature, rows).any()),
        }
        try:
            rollouts.append(Rollout(**{**defaults, **header}, **arrays))
        except RolloutValidationError as error:
            raise error.with_source(str(root)) from None
    return RolloutSet(rollouts)


def _column(table: Any, feature: str, rows: np.ndarray) -> np.ndarray:
    import pyarrow as pa

    values = table.column(feature).take(rows).combine_chunks()
    while pa.types.is_fixed_size_list(values.type) or pa.types.is_list(values.type):
        values = values.flatten()
    return np.asarray(values.to_numpy(zero_copy_only=False)).reshape(len(rows), -1)


def _consistent_fields(rollouts: RolloutSet) -> dict[str, tuple[int, ...]]:
    """Step fields present in every episode, with their per-step shapes (checked to agree)."""
    fields = {}
    for name in FEATURE_OF_FIELD:
        present = [info.has(name) for info in rollouts.infos]
        if all(present):
            fields[name] = rollouts.shape(name)
        elif any(present):
            lacking = rollouts.infos[present.index(False)].episode_id
            raise RolloutValidationError("is present in some episodes but not this one; a LeRobot dataset needs "
                                         "the same features in every episode", episode_id=lacking, field=name)
    return fields
