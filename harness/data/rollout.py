"""One episode of a policy in an environment: the unit every detector consumes.

A :class:`Rollout` holds per-step arrays (actions and the policy's embeddings)
and per-episode facts (who ran it, where, whether it succeeded). It validates
itself on construction, so a rollout that exists is a rollout that is sound.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.data.errors import RolloutValidationError

#: Per-step array fields, with the number of dimensions each has (the first is time).
STEP_FIELD_NDIM: dict[str, int] = {
    "actions": 2,
    "state_emb": 2,
    "action_emb": 2,
    "obs_state": 2,
    "latent": 2,
    "sampled_chunks": 4,
}
#: Per-step fields every rollout has.
REQUIRED_STEP_FIELDS: tuple[str, ...] = ("actions", "state_emb", "action_emb")
#: Per-step fields a rollout may lack (``None``).
OPTIONAL_STEP_FIELDS: tuple[str, ...] = ("obs_state", "latent", "sampled_chunks")
STEP_FIELDS: tuple[str, ...] = REQUIRED_STEP_FIELDS + OPTIONAL_STEP_FIELDS
#: Per-episode scalar fields, in the order of :class:`EpisodeInfo`.
HEADER_FIELDS: tuple[str, ...] = (
    "episode_id", "policy", "env", "task", "domain", "seed", "success",
    "exec_horizon", "failure_mode", "failure_onset",
)


@dataclass(frozen=True)
class EpisodeInfo:
    """Everything about an episode except its per-step arrays; cheap to read from a store.

    ``shapes`` maps each present step field to its per-step shape (the shape
    without the leading time axis), ``length`` is the number of steps T.
    """

    episode_id: str
    policy: str
    env: str
    task: str
    domain: str
    seed: int
    success: bool
    exec_horizon: int | None
    failure_mode: str | None
    failure_onset: int | None
    length: int
    shapes: dict[str, tuple[int, ...]]
    meta: dict[str, Any] = field(default_factory=dict)

    def has(self, field_name: str) -> bool:
        """Whether the episode carries the per-step field ``field_name``."""
        return field_name in self.shapes

    @property
    def source(self) -> str:
        """The fingerprint of the network and setting that produced the embeddings, for learned projections.

        ``<policy name>@<env>#<hash>``, the hash over the policy plugin, the checkpoint's content hash
        (``meta["checkpoint_sha256"]``; its path where the hash was not recorded), the policy options and
        the environment. The display name alone is not enough: two separately trained networks may both be
        called ``act``, and their feature spaces have nothing in common. Episodes without collection
        metadata (built in code) fall back to the display name and env.
        """
        meta = self.meta or {}
        parts = {"plugin": meta.get("policy_id", self.policy),
                 "model": meta.get("checkpoint_sha256") or meta.get("checkpoint"),
                 "options": meta.get("options") or {}, "env": self.env}
        digest = hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:10]
        return f"{self.policy}@{self.env}#{digest}"

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict (shapes as lists)."""
        data = dataclasses.asdict(self)
        data["shapes"] = {k: list(v) for k, v in self.shapes.items()}
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeInfo:
        """Inverse of :meth:`to_json`."""
        values = dict(data)
        values["shapes"] = {k: tuple(v) for k, v in values["shapes"].items()}
        return cls(**values)


@dataclass(eq=False)
class Rollout:
    """A validated episode.

    Arrays are indexed by step first: ``actions[T, A]``, ``state_emb[T, Ds]``,
    ``action_emb[T, Da]``, optional ``obs_state[T, K]``, ``latent[T, D]`` and
    ``sampled_chunks[T, N, H, A]`` (N sampled action chunks of horizon H per
    step). ``success`` is the episode outcome; the failure label detectors
    predict is ``not success``. ``failure_mode`` and ``failure_onset`` (a step
    index) describe labelled failures, injected or annotated. ``domain`` tells
    simulation from reality, for example ``sim/maniskill`` or ``real``.
    Floating arrays keep their dtype (float32 or float64); other numbers become float64.
    """

    episode_id: str
    policy: str
    env: str
    task: str
    domain: str
    seed: int
    success: bool
    actions: np.ndarray
    state_emb: np.ndarray
    action_emb: np.ndarray
    obs_state: np.ndarray | None = None
    latent: np.ndarray | None = None
    sampled_chunks: np.ndarray | None = None
    exec_horizon: int | None = None
    failure_mode: str | None = None
    failure_onset: int | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.episode_id = str(self.episode_id)
        if not self.episode_id:
            raise RolloutValidationError("episode_id is empty", field="episode_id")
        self.success = _as_bool(self.success, self.episode_id)
        self.seed = _as_int(self.seed, self.episode_id, "seed")
        self.exec_horizon = _as_optional_int(self.exec_horizon, self.episode_id, "exec_horizon")
        self.failure_onset = _as_optional_int(self.failure_onset, self.episode_id, "failure_onset")
        for name in ("policy", "env", "task", "domain"):
            setattr(self, name, str(getattr(self, name)))
        self.meta = dict(self.meta or {})
        for name in STEP_FIELDS:
            value = getattr(self, name)
            if value is None:
                if name in REQUIRED_STEP_FIELDS:
                    raise RolloutValidationError("is required but missing", episode_id=self.episode_id, field=name)
                continue
            setattr(self, name, _as_step_array(value, STEP_FIELD_NDIM[name], self.episode_id, name))
        self._check_lengths()
        if self.failure_onset is not None and not 0 <= self.failure_onset < self.length:
            raise RolloutValidationError(
                f"failure_onset {self.failure_onset} is outside the episode's steps 0..{self.length - 1}",
                episode_id=self.episode_id, field="failure_onset")

    def _check_lengths(self) -> None:
        length = len(self.actions)
        for name in self.present_fields()[1:]:
            n = len(getattr(self, name))
            if n != length:
                raise RolloutValidationError(
                    f"has {n} steps but 'actions' has {length}", episode_id=self.episode_id, field=name)

    @property
    def length(self) -> int:
        """Number of steps T."""
        return len(self.actions)

    @property
    def label(self) -> int:
        """Failure label: 1 for a failed episode, 0 for a success."""
        return int(not self.success)

    def present_fields(self) -> list[str]:
        """The step fields this rollout carries, required ones first."""
        return [name for name in STEP_FIELDS if getattr(self, name) is not None]

    def has(self, field_name: str) -> bool:
        """Whether the per-step field ``field_name`` is present."""
        return getattr(self, field_name, None) is not None

    def info(self) -> EpisodeInfo:
        """The episode's :class:`EpisodeInfo` (header without arrays)."""
        header = {name: getattr(self, name) for name in HEADER_FIELDS}
        shapes = {name: tuple(getattr(self, name).shape[1:]) for name in self.present_fields()}
        return EpisodeInfo(**header, length=self.length, shapes=shapes, meta=dict(self.meta))

    def replace(self, **changes: Any) -> Rollout:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _as_step_array(value: Any, ndim: int, episode_id: str, name: str) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype not in (np.float32, np.float64):
        if not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_):
            raise RolloutValidationError(f"has non-numeric dtype {array.dtype}", episode_id=episode_id, field=name)
        array = array.astype(np.float64)
    if ndim == 2 and array.ndim == 1:
        array = array[:, None]
    if array.ndim != ndim:
        raise RolloutValidationError(
            f"must have {ndim} dimensions (time first), got shape {array.shape}", episode_id=episode_id, field=name)
    if len(array) == 0:
        raise RolloutValidationError("has no steps", episode_id=episode_id, field=name)
    if any(size == 0 for size in array.shape[1:]):
        raise RolloutValidationError(f"has a zero-sized dimension, shape {array.shape}",
                                     episode_id=episode_id, field=name)
    finite = np.isfinite(array.reshape(len(array), -1)).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise RolloutValidationError(
            f"has non-finite values (NaN or Inf) at step(s) {_list_steps(bad)}", episode_id=episode_id, field=name)
    return array


def _list_steps(steps: np.ndarray, limit: int = 5) -> str:
    shown = ", ".join(str(int(s)) for s in steps[:limit])
    return shown + (f" and {len(steps) - limit} more" if len(steps) > limit else "")


def _as_bool(value: Any, episode_id: str) -> bool:
    if isinstance(value, (bool, np.bool_)) or value in (0, 1):
        return bool(value)
    raise RolloutValidationError(f"must be a bool, got {value!r}", episode_id=episode_id, field="success")


def _as_int(value: Any, episode_id: str, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise RolloutValidationError(f"must be an int, got {value!r}", episode_id=episode_id, field=name)
    return int(value)


def _as_optional_int(value: Any, episode_id: str, name: str) -> int | None:
    return None if value is None else _as_int(value, episode_id, name)
