"""Expert demonstrations recorded as a LeRobotDataset v3.0 on disk, offline: the training data of learned policies."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from harness.collect import EpisodeResult, EpisodeSpec, run_episode
from harness.data.lerobot_format import LeRobotEpisode, write_lerobot_episodes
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


def record_demos(env_id: str, episodes: int, root: str | Path, *, seed: int = 0, obs_mode: ObsMode = "state",
                 progress: Callable[[int], None] | None = None) -> DemoSummary:
    """Run the env's scripted expert on seeds ``seed, seed + 1, ...`` and keep ``episodes`` successful ones.

    Only successes are demonstrations; failed expert episodes are skipped.
    The dataset's ``repo_id`` is the env id and its task string the env id.
    ``progress(k)`` is called after each kept episode.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    root = Path(root)
    spec = EpisodeSpec(env_id, seed, env_options={"obs_mode": obs_mode})
    env = spec.make_env()
    fps = int(env.metadata["render_fps"])  # control steps per second: 20 on the Panda, 50 on ALOHA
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
                if progress is not None:
                    progress(len(kept))
    finally:
        env.close()
    first = {key: values[0] for key, values in kept[0].observations.items()}
    features = dataset_features(first, kept[0].actions.shape[1], obs_mode)
    write_lerobot_episodes((LeRobotEpisode(env_id, dataset_columns(r.observations, r.actions, obs_mode))
                            for r in kept), features, root, repo_id=env_id.replace(":", "/"), fps=fps)
    return DemoSummary(root, len(kept), sum(r.length for r in kept), attempts)
