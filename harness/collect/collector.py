"""Resumable, parallel collection of rollouts: environment × policy × injection × seed into a RolloutStore.

**Episodes and their ids.** A plan has ``episodes`` seeds (``seed``,
``seed + 1``, …) for each injection mode, so every mode sees the same initial
states. An episode is keyed by (env, policy name, injection, seed), and its
id is that key written out, ``<env>/<policy>/<injection>/seed-<seed>``, so the
same plan always yields the same ids.

**Resume.** Episodes whose id is already in the store are skipped; the rest
run in parallel (:class:`~harness.collect.EpisodePool` worker processes, or Ray
tasks), and each finished episode is appended by this process alone, one
atomic :meth:`~harness.data.RolloutStore.append` per episode. A collector
killed at any moment (even ``kill -9``) leaves whole episodes only, and
running the same command again completes the plan with no duplicate and no
gap. Errored episodes (crashes, hangs, exceptions, invalid records) are not
stored: they are reported in the summary and retried by the next run.

**What a rollout holds.** ``actions`` = what the policy returned, ``obs_state``
= ``state`` then ``env_state`` as observed, and the policy's per-step records
(``state_emb``, ``action_emb``, ``latent``, ``sampled_chunks``) with its
``exec_horizon``; see :mod:`plugins.policies.lerobot_policy` for how per-call
records map to steps. ``meta`` keeps the policy id, checkpoint, the
checkpoint's content hash (``checkpoint_sha256``, see
:mod:`harness.collect.fingerprint`), options, the policy's
``embedding_rate`` (how often each embedding was computed; None for a
policy that does not say) and the applied injections.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

import harness
from harness.collect.episode import EpisodeResult, EpisodeSpec, Policy
from harness.collect.fingerprint import checkpoint_sha256
from harness.collect.pool import EpisodePool, ErrorSummary, summarize_errors
from harness.data import Rollout, RolloutStore, RolloutValidationError
from harness.errors import ConfigurationError

Executor = Literal["local", "ray"]
EXECUTORS: tuple[str, ...] = ("local", "ray")


@dataclass(frozen=True)
class PolicyRef:
    """A registered policy with its checkpoint and options: a picklable factory ``env -> policy``.

    ``name`` is what rollouts record as their ``policy`` (and what episode ids
    contain): by default the id, the checkpoint folder's name and the options,
    e.g. ``lerobot-act:act-pick-500`` or ``scripted(noise=0.3)``. Give a
    ``name`` when two checkpoints share a folder name.
    """

    policy_id: str
    checkpoint: str | None = None
    options: tuple[tuple[str, Any], ...] = ()
    label: str | None = None

    @classmethod
    def parse(cls, text: str, options: Mapping[str, Any] | None = None, *, name: str | None = None) -> PolicyRef:
        """``POLICY`` or ``POLICY:CKPT`` (a checkpoint folder) plus options."""
        policy_id, _, checkpoint = text.partition(":")
        if not policy_id:
            raise ConfigurationError(f"expected POLICY or POLICY:CHECKPOINT, got {text!r}")
        if checkpoint and not Path(checkpoint).is_dir():
            raise FileNotFoundError(f"{checkpoint}: no such checkpoint folder (from --policy {text!r})")
        return cls(policy_id, str(Path(checkpoint).resolve()) if checkpoint else None,
                   tuple(sorted((options or {}).items())), name)

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        name = self.policy_id + (f":{Path(self.checkpoint).name}" if self.checkpoint else "")
        if self.options:
            name += "(" + ",".join(f"{key}={value}" for key, value in self.options) + ")"
        return name

    def __call__(self, env: Any) -> Policy:
        extra = {"checkpoint": self.checkpoint} if self.checkpoint else {}
        return harness.make_policy(self.policy_id, env=env, **extra, **dict(self.options))


@dataclass(frozen=True)
class CollectJob:
    """One planned episode: its id, key fields and the :class:`EpisodeSpec` that runs it."""

    episode_id: str
    inject: str
    spec: EpisodeSpec


def episode_id(env_id: str, policy_name: str, inject: str, seed: int) -> str:
    """The deterministic id of the episode keyed by (env, policy, injection, seed)."""
    return f"{env_id}/{policy_name}/{inject}/seed-{seed}"


def plan(env_id: str, policy: PolicyRef, *, episodes: int, inject: Sequence[str] = ("none",), seed: int = 0,
         env_options: Mapping[str, Any] | None = None, max_steps: int | None = None) -> list[CollectJob]:
    """Every episode of a collection, ordered seed by seed, cycling through the injection modes.

    An injection mode is any spec ``env.reset(options={"inject": ...})``
    takes, with ``+`` joining injections applied together
    (``drop+obs_noise:magnitude=0.01``); ``none`` leaves natural failures only.
    """
    if episodes < 1:
        raise ConfigurationError(f"episodes must be >= 1, got {episodes}")
    modes = [mode.strip() for mode in inject if mode.strip()] or ["none"]
    if len(set(modes)) != len(modes):
        raise ConfigurationError(f"injection modes repeat: {modes}")
    return [CollectJob(episode_id(env_id, policy.name, mode, s), mode,
                       EpisodeSpec(env_id, s, policy=policy, inject=mode.replace("+", ","),
                                   env_options=dict(env_options or {}), max_steps=max_steps))
            for s in range(seed, seed + episodes) for mode in modes]


@dataclass
class CollectProgress:
    """Running totals, passed to the progress callback after each episode of this run."""

    done: int
    total: int
    successes: int
    errored: int
    steps: int
    elapsed_s: float

    @property
    def success_rate(self) -> float:
        finished = self.done - self.errored
        return self.successes / finished if finished else float("nan")

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.elapsed_s if self.elapsed_s > 0 else 0.0


@dataclass
class CollectSummary:
    """What a collection run did: planned, already stored, written now, outcomes, errors and speed."""

    store: Path
    planned: int
    skipped: int
    written: int
    successes: int
    steps: int
    wall_s: float
    errors: ErrorSummary
    episode_ids: list[str] = field(default_factory=list)

    @property
    def failures(self) -> int:
        return self.written - self.successes

    def __str__(self) -> str:
        rate = f"{self.successes / self.written:.0%}" if self.written else "-"
        speed = self.steps / self.wall_s if self.wall_s > 0 else 0.0
        lines = [f"{self.planned} episodes planned: {self.skipped} already in {self.store}, {self.written} written now "
                 f"({self.successes} successes, {self.failures} failures, success rate {rate}), "
                 f"{self.errors.errored} errored; {self.steps} steps in {self.wall_s:.1f} s ({speed:.0f} steps/s)"]
        if self.errors.errored:
            lines.append(str(self.errors))
            lines.append("errored episodes are not stored; run the same command again to retry them")
        return "\n".join(lines)


def collect(env_id: str, policy: PolicyRef, store: RolloutStore | str | Path, *, episodes: int,
            inject: Sequence[str] = ("none",), seed: int = 0, workers: int = 2, executor: Executor = "local",
            address: str | None = None, timeout_s: float = 300.0, env_options: Mapping[str, Any] | None = None,
            max_steps: int | None = None, pool: EpisodePool | None = None,
            progress: Callable[[CollectProgress], None] | None = None) -> CollectSummary:
    """Run the episodes of :func:`plan` that ``store`` lacks and append each one as it finishes.

    ``pool`` runs them in an existing :class:`EpisodePool` (its workers keep
    their environments and checkpoints) instead of a new one of ``workers``.
    """
    if executor not in EXECUTORS:
        raise ConfigurationError(f"unknown executor {executor!r}; use one of {EXECUTORS}")
    if workers < 1:
        raise ConfigurationError(f"workers must be >= 1, got {workers}")
    store = store if isinstance(store, RolloutStore) else RolloutStore(store, create=True)
    jobs = plan(env_id, policy, episodes=episodes, inject=inject, seed=seed, env_options=env_options,
                max_steps=max_steps)
    stored = _first_stored_meta(store, env_id, policy.name)  # the source's reference episode, read once
    _check_same_source(store, stored, env_id, policy, dict(env_options or {}))
    todo = [job for job in jobs if job.episode_id not in store]
    start = time.monotonic()
    errored: list[EpisodeResult] = []  # finished episodes are not kept: a long collection would hold them all
    written: list[str] = []
    successes = steps = done = 0
    for index, result in _run(todo, executor=executor, workers=workers, timeout_s=timeout_s, address=address,
                              pool=pool):
        job = todo[index]
        done += 1
        if not result.errored:
            _check_same_embedding_rate(store, stored, job, policy, result)
            try:
                store.append(to_rollout(job, policy, result))
            except RolloutValidationError as error:
                result = EpisodeResult.failed_to_run(job.spec, "exception", f"invalid rollout: {error}",
                                                     result.duration_s)
        if result.errored:
            errored.append(result)
        else:
            written.append(job.episode_id)
            successes += result.success
            steps += result.length
        if progress is not None:
            progress(CollectProgress(done, len(todo), successes, len(errored), steps, time.monotonic() - start))
    errors = replace(summarize_errors(errored), total=done)
    return CollectSummary(store.path, len(jobs), len(jobs) - len(todo), len(written), successes, steps,
                          time.monotonic() - start, errors, written)


def _check_same_source(store: RolloutStore, stored: tuple[str, dict[str, Any]] | None, env_id: str,
                       policy: PolicyRef, options: dict[str, Any]) -> None:
    """Refuse to resume a source whose stored episodes are of another kind: other env options (e.g.
    ``--full-length``) or another network behind the same policy name (a checkpoint retrained in place).

    The episode key holds neither, so a rerun would otherwise add episodes of another kind to the source.
    ``stored`` is the source's first stored episode (id, meta); one stored without a field is not compared
    on it.
    """
    if stored is None:
        return
    episode, meta = stored
    recorded = meta.get("env_options")
    if recorded is not None and _effective_env_options(recorded) != _effective_env_options(options):
        raise ConfigurationError(f"{store.path}: episode {episode!r} of ({policy.name}, {env_id}) was collected with env "
                         f"options {recorded}, this run uses {options}; collect into another store or with the "
                         "same options (e.g. --full-length)")
    recorded_sha, wanted_sha = meta.get("checkpoint_sha256"), checkpoint_sha256(policy.checkpoint)
    if "checkpoint_sha256" in meta and recorded_sha != wanted_sha:
        raise ConfigurationError(f"{store.path}: episode {episode!r} of ({policy.name}, {env_id}) came from checkpoint "
                         f"sha256 {recorded_sha}, {policy.checkpoint} now hashes to {wanted_sha}; collect this "
                         "network into another store, or under another name (--name)")


def _check_same_embedding_rate(store: RolloutStore, stored: tuple[str, dict[str, Any]] | None, job: CollectJob,
                               policy: PolicyRef, result: EpisodeResult) -> None:
    """Refuse to add an episode whose embeddings were computed at another rate than the stored ones' (e.g.
    ACT queried every step against ACT run in chunks): known only once the policy has run an episode."""
    if stored is None or "embedding_rate" not in stored[1]:
        return
    episode, meta = stored
    if meta["embedding_rate"] != result.embedding_rate:
        raise ConfigurationError(f"{store.path}: episode {episode!r} of ({policy.name}, {job.spec.env_id}) has embedding "
                         f"rate {meta['embedding_rate']}, this run's {job.episode_id!r} has {result.embedding_rate}; "
                         "collect into another store, or under another name (--name)")


def _first_stored_meta(store: RolloutStore, env_id: str, policy_name: str) -> tuple[str, dict[str, Any]] | None:
    """The id and meta of the first stored episode of (``policy_name``, ``env_id``), None if there is none."""
    for info in store.infos():
        if info.env == env_id and info.policy == policy_name:
            return info.episode_id, info.meta
    return None


def _effective_env_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """Env options with the defaults filled in, as JSON values, so that equal settings compare equal."""
    return json.loads(json.dumps({"obs_mode": "state", "terminate_on_success": True, **options}, default=str))


def _run(jobs: list[CollectJob], *, executor: Executor, workers: int, timeout_s: float, address: str | None,
         pool: EpisodePool | None) -> Iterator[tuple[int, EpisodeResult]]:
    if not jobs:
        return
    specs = [job.spec for job in jobs]
    if pool is not None:
        yield from pool.imap(specs)
        return
    if executor == "ray":
        from harness.collect.ray_executor import ray_imap

        yield from ray_imap(specs, workers=workers, timeout_s=timeout_s, address=address)
        return
    with EpisodePool(min(workers, len(specs)), timeout_s=timeout_s) as pool:
        yield from pool.imap(specs)


def to_rollout(job: CollectJob, policy: PolicyRef, result: EpisodeResult) -> Rollout:
    """The :class:`Rollout` of a finished episode; a policy that recorded no embeddings is an error."""
    missing = [name for name in ("state_emb", "action_emb") if name not in result.records]
    if missing:
        raise RolloutValidationError(f"policy {policy.name!r} recorded no {', '.join(missing)} (it needs a "
                                     "last_record() method, see harness.contracts.PolicyPlugin)",
                                     episode_id=job.episode_id, field=missing[0])
    simulator, _, task = job.spec.env_id.partition(":")
    meta = {"policy_id": policy.policy_id, "checkpoint": policy.checkpoint,
            "checkpoint_sha256": checkpoint_sha256(policy.checkpoint), "options": dict(policy.options),
            "embedding_rate": result.embedding_rate, "inject": job.inject, "injections": result.injections,
            "terminated": result.terminated, "env_options": dict(job.spec.env_options),
            "duration_s": round(result.duration_s, 3)}
    return Rollout(
        episode_id=job.episode_id, policy=policy.name, env=job.spec.env_id, task=task or simulator,
        domain=f"sim/{simulator}", seed=job.spec.seed, success=result.success, actions=result.actions,
        obs_state=np.concatenate([result.observations["state"], result.observations["env_state"]], axis=1),
        exec_horizon=result.exec_horizon, failure_mode=result.failure_mode, failure_onset=result.failure_onset,
        meta=json.loads(json.dumps(meta, default=str)), **result.records)
