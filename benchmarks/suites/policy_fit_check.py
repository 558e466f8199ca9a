"""Does a trained state-mode policy imitate its expert? Teacher-forced action error, on and off its demos, and drift.

    .venv/bin/python benchmarks/suites/policy_fit_check.py CKPT [--option exec_horizon=15] [--demos 4]
        [--seeds 5000 5001 5002 5003]

A policy that fails in closed loop either fits its demonstrations badly, fits them but not new episodes of the
same expert, or fits both and still drifts once its own actions choose what it sees next. Three measurements
tell these apart:

* **demos**: the checkpoint's first ``--demos`` training demonstrations, fed step by step (teacher forcing: the
  policy sees the demonstration's observations, whatever it would have done), against the actions recorded;
* **held-out**: the same on new expert episodes of ``--seeds`` (successful ones only);
* **drift**: the policy in closed loop from each held-out seed's initial state; the largest joint difference from
  the expert's trajectory, at the steps of ``--at``, and whether each succeeded.

Action errors are mean squared errors over steps and dimensions, each dimension divided by the demonstrations'
action standard deviation, so 1.0 is the error of predicting the mean action. Everything is seeded (the policy
is reset with the episode's seed), so the same arguments print the same numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from harness import make_policy
from harness.collect.episode import EpisodeResult, EpisodeSpec, Policy, run_episode
from plugins.policies.checkpoints import CheckpointInfo
from plugins.policies.demos import demo_repo_id
from plugins.policies.features import ACTION, OBS_KEY, observation_features

Episode = tuple[dict[str, np.ndarray], np.ndarray]  # per-step observations (by observation key), actions


def demo_dataset(checkpoint: Path) -> Any:
    """The checkpoint's demonstrations, loaded as its trainer loaded them (:mod:`plugins.policies.training`)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(demo_repo_id(CheckpointInfo.read(checkpoint).envs), root=checkpoint / "demos")


def demo_episodes(dataset: Any, count: int) -> list[Episode]:
    """The first ``count`` demonstrations of ``dataset``, as observations and actions per step."""
    frames = dataset.hf_dataset.to_pandas()
    features = observation_features("state")
    episodes = []
    for index in sorted(frames["episode_index"].unique())[:count]:
        rows = frames[frames["episode_index"] == index].sort_values("frame_index")
        observations = {OBS_KEY[name]: np.stack(rows[name].to_numpy()).astype(np.float32) for name in features}
        episodes.append((observations, np.stack(rows[ACTION].to_numpy()).astype(np.float32)))
    return episodes


def action_scale(dataset: Any) -> np.ndarray:
    """The demonstrations' per-dimension action standard deviation, the unit of :func:`action_error`."""
    return np.asarray(dataset.meta.stats[ACTION]["std"], np.float64).reshape(-1) + 1e-6


def action_error(policy: Policy, episode: Episode, seed: int, scale: np.ndarray) -> float:
    """Teacher-forced mean squared action error of ``policy`` over one episode, per dimension in units of ``scale``."""
    observations, actions = episode
    policy.reset(seed)
    predicted = np.stack([policy.act({key: values[t] for key, values in observations.items()})
                          for t in range(len(actions))])
    return float(np.mean(((predicted - actions) / scale) ** 2))


def drift(policy_run: EpisodeResult, expert_run: EpisodeResult, at: list[int]) -> list[float]:
    """The largest joint-state difference between the two runs at each step of ``at`` (NaN past either's end)."""
    ours, theirs = policy_run.observations["state"], expert_run.observations["state"]
    return [float(np.abs(ours[t] - theirs[t]).max()) if t < min(len(ours), len(theirs)) else float("nan")
            for t in at]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--option", action="append", default=[], help="policy option KEY=VALUE (JSON value)")
    parser.add_argument("--demos", type=int, default=4)
    parser.add_argument("--seeds", type=int, nargs="+", default=[5000, 5001, 5002, 5003])
    parser.add_argument("--at", type=int, nargs="+", default=[20, 50, 100, 150])
    args = parser.parse_args()
    info = CheckpointInfo.read(args.checkpoint)
    if info.obs_mode != "state":
        raise SystemExit(f"{args.checkpoint}: obs_mode {info.obs_mode!r}; this check reads state-mode demos only")
    options = {key: json.loads(value) for key, value in (option.split("=", 1) for option in args.option)}
    dataset = demo_dataset(args.checkpoint)
    scale = action_scale(dataset)
    env_options = {"obs_mode": "state"}
    env = EpisodeSpec(info.env, 0, env_options=env_options).make_env()
    def new_policy(_env: object = None) -> Policy:  # an EpisodeSpec policy factory
        return make_policy(info.policy, checkpoint=str(args.checkpoint), **options)

    policy = new_policy()

    demos = [action_error(policy, episode, index, scale)
             for index, episode in enumerate(demo_episodes(dataset, args.demos))]
    print(f"{args.checkpoint.name} {options or ''}")
    print(f"  demos     action error {np.mean(demos):.4f}  per episode {np.round(demos, 4).tolist()}")
    held_out, drifts, outcomes = [], [], []
    for seed in args.seeds:
        expert = run_episode(EpisodeSpec(info.env, seed, env_options=env_options), env=env)
        if not expert.success:
            continue
        held_out.append(action_error(policy, (expert.observations, expert.actions), seed, scale))
        ours = run_episode(EpisodeSpec(info.env, seed, policy=new_policy, env_options=env_options), env=env)
        drifts.append(drift(ours, expert, args.at))
        outcomes.append(ours.success)
    env.close()
    print(f"  held-out  action error {np.mean(held_out):.4f}  per episode {np.round(held_out, 4).tolist()}"
          f"  ({len(held_out)} of {len(args.seeds)} expert episodes succeeded)")
    print(f"  drift     largest joint difference (rad or gripper units) at steps {args.at}: "
          f"{np.round(np.nanmean(drifts, axis=0), 3).tolist()}; policy succeeded in {sum(outcomes)} of "
          f"{len(outcomes)}")


if __name__ == "__main__":
    main()
