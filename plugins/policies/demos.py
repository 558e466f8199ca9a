"""Expert demonstrations recorded as a LeRobotDataset v3.0 on disk, offline: the training data of learned policies."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from harness.collect import EpisodeResult, EpisodeSpec, run_episode
from harness.data.lerobot_format import LeRobotEpisode, write_lerobot_episodes
from plugins.policies.demo_noise import DemoNoise, NoisyExecution
from plugins.policies.features import ObsMode, dataset_columns, dataset_features

#: Give up when this many times the requested number of demonstrations were tried without enough successes.
MAX_ATTEMPTS_FACTOR = 3


@dataclass(frozen=True)
class DemoSummary:
    """What :func:`record_demos` wrote: the dataset folder, how many episodes and frames, and the seeds tried."""

    root: Path
    episodes: int
    frames: int
    attempts: int


def record_demos(env_ids: str | Sequence[str], episodes: int, root: str | Path, *, seed: int = 0,
                 obs_mode: ObsMode = "state", noise: DemoNoise | None = None,
                 progress: Callable[[int], None] | None = None) -> DemoSummary:
    """Run each env's scripted expert on seeds ``seed, seed + 1, ...`` and keep ``episodes`` successful ones per env.

    Only successes are demonstrations; failed expert episodes are skipped.
    Several envs (a multitask policy's tasks) go into one dataset, each
    episode's task string its env id; they must share observation shapes,
    action size and control rate. The dataset's ``repo_id`` is
    :func:`demo_repo_id`. With ``noise``, the expert's executed actions are
    perturbed and its commanded ones recorded (:mod:`plugins.policies.demo_noise`);
    success is judged on the perturbed episode. ``progress(k)`` is called after
    each kept episode (k counts over all envs).
    """
    env_ids = [env_ids] if isinstance(env_ids, str) else list(env_ids)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not env_ids or len(set(env_ids)) != len(env_ids):
        raise ValueError(f"give one or more distinct env ids, got {env_ids}")
    report = progress or (lambda done: None)
    kept: list[tuple[str, EpisodeResult]] = []
    attempts, rates = 0, dict[str, int]()
    for env_id in env_ids:
        results, tried = _record_one(env_id, episodes, seed, obs_mode, noise, rates,
                                     lambda done: report(len(kept) + done))
        if kept and _layout(results[0]) != _layout(kept[0][1]):
            raise ValueError(f"{env_id}: observations and actions {_layout(results[0])} differ from "
                             f"{kept[0][0]}'s {_layout(kept[0][1])}; a multitask dataset needs one layout")
        kept.extend((env_id, result) for result in results)
        attempts += tried
    first = {key: values[0] for key, values in kept[0][1].observations.items()}
    features = dataset_features(first, kept[0][1].actions.shape[1], obs_mode)
    write_lerobot_episodes((LeRobotEpisode(env_id, dataset_columns(r.observations, r.actions, obs_mode))
                            for env_id, r in kept), features, Path(root), repo_id=demo_repo_id(env_ids),
                           fps=rates[env_ids[0]])
    return DemoSummary(Path(root), len(kept), sum(r.length for _, r in kept), attempts)


def _layout(result: EpisodeResult) -> tuple[dict[str, tuple[int, ...]], tuple[int, ...]]:
    """The per-step shapes of an episode's observations and actions."""
    return {key: values.shape[1:] for key, values in result.observations.items()}, result.actions.shape[1:]


def demo_repo_id(env_ids: Sequence[str]) -> str:
    """The dataset name of demonstrations from ``env_ids``: the env id with ``/`` for ``:``, or ``failbench/multitask``."""
    return env_ids[0].replace(":", "/") if len(env_ids) == 1 else "failbench/multitask"


def _record_one(env_id: str, episodes: int, seed: int, obs_mode: ObsMode, noise: DemoNoise | None,
                rates: dict[str, int], progress: Callable[[int], None]) -> tuple[list[EpisodeResult], int]:
    """``episodes`` successful expert episodes of one env and the seeds tried. The env's control rate (steps per
    second) is added to ``rates``, and must equal the earlier envs' (checked before anything is recorded)."""
    env = EpisodeSpec(env_id, seed, env_options={"obs_mode": obs_mode}).make_env()
    if noise is not None:
        env = NoisyExecution(env, noise)
    rates[env_id] = int(env.metadata["render_fps"])  # 20 on the Panda, 50 on ALOHA, 80 on Sawyer
    if len(set(rates.values())) > 1:
        env.close()
        raise ValueError(f"the envs run at different control rates {rates} (steps per second); one dataset needs one")
    kept: list[EpisodeResult] = []
    attempts = 0
    try:
        while len(kept) < episodes:
            if attempts >= MAX_ATTEMPTS_FACTOR * episodes:
                raise RuntimeError(f"{env_id}: the expert succeeded in only {len(kept)} of {attempts} episodes "
                                   f"(seeds {seed}..{seed + attempts - 1}); {episodes} demonstrations were asked for")
            result = run_episode(EpisodeSpec(env_id, seed + attempts, env_options={"obs_mode": obs_mode}), env=env)
            attempts += 1
            if result.errored:
                raise RuntimeError(f"{env_id} seed {result.seed}: expert episode errored: {result.error}")
            if result.success:
                kept.append(result)
                progress(len(kept))
    finally:
        env.close()
    return kept, attempts
