"""One episode: an environment id, a policy factory, a seed and an injection in; per-step arrays out."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import gymnasium
import numpy as np

import harness

ErrorKind = Literal["exception", "crash", "timeout"]
#: The :class:`~harness.contracts.StepRecord` fields an episode keeps per step.
RECORD_FIELDS = ("state_emb", "action_emb", "latent", "sampled_chunks")


@runtime_checkable
class Policy(Protocol):
    """What the runner needs from a policy: a reset per episode and an action per observation."""

    def reset(self, seed: int) -> None:
        """Start a new episode."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action for ``obs``."""


#: Builds a policy for an environment, in the process that runs the episode; must be picklable
#: (a module-level function or class, or a ``functools.partial`` of one).
PolicyFactory = Callable[[gymnasium.Env], Policy]


def expert_policy(env: gymnasium.Env) -> Policy:
    """The environment's scripted expert: ``env.make_expert()``, for environments that offer one."""
    try:
        make_expert = env.get_wrapper_attr("make_expert")
    except AttributeError:
        raise TypeError(f"{env} offers no scripted expert (no make_expert method)") from None
    return make_expert()


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode; the same spec gives the same trajectory.

    ``env_options`` are passed to :func:`harness.make_env` (``obs_mode``,
    ``control``, ...); ``inject`` and ``randomize`` are given per episode
    through ``env.reset(options=...)``, so one environment serves episodes
    with different injections. ``max_steps`` overrides the task's step limit.
    """

    env_id: str
    seed: int
    policy: PolicyFactory = expert_policy
    inject: Any = None
    randomize: Any = None
    env_options: Mapping[str, Any] = field(default_factory=dict)
    max_steps: int | None = None

    def env_key(self) -> tuple[str, str]:
        """What identifies the environment this episode can run in (episodes with equal keys share one)."""
        options = {**self.env_options, "max_steps": self.max_steps}
        return self.env_id, repr(sorted(options.items()))

    def make_env(self) -> gymnasium.Env:
        options = dict(self.env_options)
        if self.max_steps is not None:
            options["max_steps"] = self.max_steps
        return harness.make_env(self.env_id, seed=self.seed, **options)


@dataclass
class EpisodeResult:
    """A finished (or errored) episode.

    ``observations[key]`` has one entry per step: what the policy saw before
    the action of that step; ``actions[T, A]``; ``step_success[T]`` is
    ``info["success"]`` after each step and ``success`` the episode outcome:
    success at any step (the last one, when the env ends episodes at success;
    ``terminate_on_success=False`` runs to the step limit). ``failure_mode`` / ``failure_onset`` are the applied
    injection labels. ``records`` holds what a policy with ``last_record()``
    (a :class:`~harness.contracts.PolicyPlugin`) reported at each step, stacked
    per field (``state_emb``, ``action_emb``, ``latent``, ``sampled_chunks``;
    fields it left ``None`` are absent), with its ``exec_horizon`` and
    ``embedding_rate`` (how often each embedding was computed); all are
    empty (None) for a plain :class:`Policy`. An errored episode (``errored``, with ``error_kind`` and
    ``error``) is neither a success nor a failure.
    """

    env_id: str
    seed: int
    observations: dict[str, np.ndarray]
    actions: np.ndarray
    step_success: np.ndarray
    success: bool
    failure_mode: str = "none"
    failure_onset: int | None = None
    injections: list[dict[str, Any]] = field(default_factory=list)
    records: dict[str, np.ndarray] = field(default_factory=dict)
    exec_horizon: int | None = None
    embedding_rate: dict[str, str] | None = None
    terminated: bool = False
    truncated: bool = False
    duration_s: float = 0.0
    errored: bool = False
    error_kind: ErrorKind | None = None
    error: str | None = None

    @property
    def length(self) -> int:
        return len(self.actions)

    @classmethod
    def failed_to_run(cls, spec: EpisodeSpec, kind: ErrorKind, error: str, duration_s: float = 0.0) -> EpisodeResult:
        """The result of an episode that errored before it could finish."""
        return cls(spec.env_id, spec.seed, {}, np.zeros((0, 0), np.float32), np.zeros(0, bool), False,
                   duration_s=duration_s, errored=True, error_kind=kind, error=error)


def run_episode(spec: EpisodeSpec, env: gymnasium.Env | None = None) -> EpisodeResult:
    """Run ``spec`` in this process, in ``env`` if given (built from the spec otherwise, and closed after).

    An exception from the environment or the policy gives an errored result
    with its traceback instead of propagating.
    """
    start = time.perf_counter()
    own = env is None
    try:
        if env is None:
            env = spec.make_env()
        return _run(spec, env, start)
    except Exception as error:
        text = f"{type(error).__name__}: {error}\n{traceback.format_exc(limit=8)}"
        return EpisodeResult.failed_to_run(spec, "exception", text, time.perf_counter() - start)
    finally:
        if own and env is not None:
            env.close()


def _run(spec: EpisodeSpec, env: gymnasium.Env, start: float) -> EpisodeResult:
    policy = spec.policy(env)
    obs, info = env.reset(seed=spec.seed, options={"inject": spec.inject, "randomize": spec.randomize})
    policy.reset(spec.seed)
    observations: dict[str, list[np.ndarray]] = {key: [] for key in obs}
    actions, step_success = [], []
    last_record = getattr(policy, "last_record", None)
    records: dict[str, list[np.ndarray]] = {}
    terminated = truncated = False
    while not (terminated or truncated):
        for key, value in obs.items():
            observations[key].append(np.array(value, copy=True))
        action = np.asarray(policy.act(obs), dtype=np.float32)
        if last_record is not None:
            _add_record(records, last_record())
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        step_success.append(bool(info["success"]))
    return EpisodeResult(
        spec.env_id, spec.seed, {key: np.stack(values) for key, values in observations.items()},
        np.stack(actions), np.array(step_success), any(step_success),
        failure_mode=info.get("failure_mode", "none"), failure_onset=info.get("failure_onset"),
        injections=list(info.get("injections", [])),
        records={name: np.stack(values) for name, values in records.items()},
        exec_horizon=getattr(policy, "exec_horizon", None) if last_record is not None else None,
        embedding_rate=_embedding_rate(policy) if last_record is not None else None,
        terminated=bool(terminated), truncated=bool(truncated), duration_s=time.perf_counter() - start)


def _add_record(records: dict[str, list[np.ndarray]], record: Any) -> None:
    for name in RECORD_FIELDS:
        value = getattr(record, name)
        if value is not None:
            records.setdefault(name, []).append(np.asarray(value))


def _embedding_rate(policy: Policy) -> dict[str, str] | None:
    """The policy's :attr:`~harness.contracts.PolicyPlugin.embedding_rate` as a plain dict, None if it has none."""
    rate = getattr(policy, "embedding_rate", None)
    return None if rate is None else dict(rate)
