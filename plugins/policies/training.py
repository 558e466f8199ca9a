"""Train a LeRobot ACT or Diffusion Policy on scripted-expert demonstrations, offline, and save a checkpoint.

:func:`train_policy` records ``demos`` successful expert episodes as a
LeRobotDataset v3.0, loads it through ``LeRobotDataset`` with the policy's
chunk offsets (``delta_timestamps``), normalises with the dataset's
statistics (lerobot 0.4.4 keeps normalisation outside the policy, in the
pre/post-processors) and optimises with the policy's own optimizer preset at
a constant learning rate. Everything is seeded: the same arguments give the
same checkpoint. The folder appears only when training finished
(:func:`harness.atomic.atomic_directory`). See :mod:`plugins.policies.checkpoints`
for the folder layout and the default sizes.

Undertrained checkpoints (fewer ``steps`` or ``demos``) are how failbench
gets policies with natural failures; see the README's recipe.

``ema_decay`` keeps an exponential moving average of the weights over the
training steps (as the Diffusion Policy paper trains) and saves the average as
the checkpoint's weights: a constant learning rate leaves the last step's
weights a noisy draw around where training has got to, and the average is
the smoother estimate. The raw weights are saved beside it
(``training_weights.safetensors``) so that a continuation resumes from them.

A budget can grow without starting over: ``continue_from`` trains an existing
checkpoint further, on its own demonstrations, from its weights and (when the
checkpoint saved it, as every checkpoint written here does) its optimizer
state. The continuation draws its batches and dropout from ``seed + steps
already done``, so N + M steps continued are a valid M-step continuation, not
a bit-identical copy of N + M steps from scratch.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import random
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from harness.atomic import atomic_directory
from harness.errors import ConfigurationError
from plugins.policies.checkpoints import CheckpointInfo, make_config, policy_type
from plugins.policies.demo_noise import DemoNoise
from plugins.policies.demos import demo_repo_id, record_demos
from plugins.policies.features import ObsMode

#: Called as ``progress(stage, done, total, loss)``; stage is ``"demos"`` or ``"train"`` (loss None for demos).
TrainProgress = Callable[[str, int, int, "float | None"], None]
GRAD_CLIP_NORM = 10.0
#: The optimizer's state, saved beside the weights so that training can be continued (``continue_from``).
OPTIMIZER_STATE = "optimizer_state.pt"
#: The raw weights of a checkpoint whose ``model.safetensors`` holds their moving average (``ema_decay``).
TRAINING_WEIGHTS = "training_weights.safetensors"


def train_policy(policy_id: str, env_id: str | Sequence[str], out: str | Path, *, demos: int = 50, steps: int = 2000,
                 batch_size: int = 32, seed: int = 0, obs_mode: ObsMode = "state",
                 overrides: dict[str, Any] | None = None, progress: TrainProgress | None = None,
                 continue_from: str | Path | None = None, reset_optimizer: bool = False,
                 demo_noise: DemoNoise | Mapping[str, float] | None = None,
                 ema_decay: float | None = None) -> CheckpointInfo:
    """Record demonstrations, train ``policy_id`` (``lerobot-act`` or ``lerobot-diffusion``) and save it at ``out``.

    ``env_id`` may list several envs: a multitask policy, trained on ``demos``
    demonstrations of each (the Meta-World tasks tell the policy which task
    it is in through ``env_state``'s task one-hot). ``overrides`` set LeRobot
    config fields (``dim_model``, ``down_dims``, ``chunk_size``, ...). ``out`` must not exist.
    ``demo_noise`` perturbs the expert's executed actions while its commanded
    ones are recorded (:mod:`plugins.policies.demo_noise`), for demonstrations
    that show the way back to the expert's path. ``ema_decay`` (in (0, 1)) saves the weights' exponential
    moving average, updated after every step, as the checkpoint's weights.

    ``continue_from`` names a checkpoint of the same policy, envs, obs mode, demos, demo noise, batch size,
    seed and overrides; its ``steps`` more steps are trained and the new checkpoint records the total. Its
    optimizer state is restored unless ``reset_optimizer`` (or the checkpoint has none): a fresh optimizer
    reproduces a continuation of a checkpoint written before optimizer states were saved. A continuation
    trains from the checkpoint's raw weights; with ``ema_decay`` its average starts from the checkpoint's
    saved weights (the previous average, or the raw weights of a checkpoint trained without one).
    """
    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from safetensors.torch import load_model, save_model

    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: already exists; choose a new checkpoint folder")
    if steps < 1 or batch_size < 1:
        raise ConfigurationError(f"steps and batch_size must be >= 1, got {steps} and {batch_size}")
    if ema_decay is not None and not 0 < ema_decay < 1:
        raise ConfigurationError(f"ema_decay must lie in (0, 1), got {ema_decay}")
    policy_type(policy_id)
    env_ids = [env_id] if isinstance(env_id, str) else list(env_id)
    if isinstance(demo_noise, Mapping):
        demo_noise = DemoNoise(**demo_noise)
    if demo_noise is not None and demo_noise.std == 0:
        demo_noise = None  # the clean demonstrations, recorded as such
    noise_fields = None if demo_noise is None else dataclasses.asdict(demo_noise)  # as the sidecar records it
    report = progress or (lambda *args: None)
    overrides = dict(overrides or {})
    previous = None if continue_from is None else _continuable(
        Path(continue_from), policy=policy_id, env=",".join(env_ids), obs_mode=obs_mode, demos=demos,
        batch_size=batch_size, seed=seed, overrides=overrides, demo_noise=noise_fields)
    steps_done = 0 if previous is None else previous.steps
    with atomic_directory(out) as stage:
        total = demos * len(env_ids)
        if previous is None:
            summary = record_demos(env_ids, demos, stage / "demos", seed=seed, obs_mode=obs_mode, noise=demo_noise,
                                   progress=lambda done: report("demos", done, total, None))
            demo_episodes, demo_frames = summary.episodes, summary.frames
        else:
            shutil.copytree(Path(continue_from) / "demos", stage / "demos")
            demo_episodes, demo_frames = previous.demos, previous.demo_frames
            report("demos", total, total, None)
        run_seed = seed + steps_done
        _seed_everything(run_seed)
        probe = LeRobotDataset(demo_repo_id(env_ids), root=stage / "demos")
        config = make_config(policy_id, probe.meta.features, **overrides)
        dataset = LeRobotDataset(demo_repo_id(env_ids), root=stage / "demos",
                                 delta_timestamps=resolve_delta_timestamps(config, probe.meta))
        policy_class = get_policy_class(config.type)
        policy = policy_class(config) if previous is None else policy_class.from_pretrained(
            str(continue_from), config=config, local_files_only=True)
        average = None if ema_decay is None else WeightAverage(policy, ema_decay)
        if previous is not None and (Path(continue_from) / TRAINING_WEIGHTS).exists():
            load_model(policy, str(Path(continue_from) / TRAINING_WEIGHTS))
        preprocess, postprocess = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
        optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
        saved_state = None if previous is None else Path(continue_from) / OPTIMIZER_STATE
        optimizer_continued = saved_state is not None and saved_state.exists() and not reset_optimizer
        if optimizer_continued:
            optimizer.load_state_dict(torch.load(saved_state, weights_only=True))
        loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True, drop_last=False,
                                             generator=torch.Generator().manual_seed(run_seed))
        policy.train()
        loss_value, step = float("nan"), 0
        while step < steps:
            for batch in loader:
                loss, _ = policy.forward(preprocess(batch))
                optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), GRAD_CLIP_NORM)
                optimizer.step()
                if average is not None:
                    average.update(policy)
                step += 1
                loss_value = float(loss.detach())
                report("train", step, steps, loss_value)
                if step == steps:
                    break
        if not np.isfinite(loss_value):
            raise FloatingPointError(f"{policy_id} on {', '.join(env_ids)}: training loss became {loss_value} at "
                                     f"step {step}")
        policy.eval()
        if average is None:
            policy.save_pretrained(stage)
        else:
            average.model.save_pretrained(stage)
            save_model(policy, str(stage / TRAINING_WEIGHTS))
        preprocess.save_pretrained(stage)
        postprocess.save_pretrained(stage)
        torch.save(optimizer.state_dict(), stage / OPTIMIZER_STATE)
        continued = None if previous is None else {
            "checkpoint": str(continue_from), "steps": steps_done, "optimizer_state": optimizer_continued}
        info = CheckpointInfo(policy_id, ",".join(env_ids), obs_mode, demo_episodes, demo_frames,
                              steps_done + steps, batch_size, seed, loss_value, overrides, continued,
                              noise_fields, ema_decay)
        info.write(stage)
    return info


class WeightAverage:
    """An exponential moving average of a model's floating-point weights (buffers that are not are copied).

    ``model`` is a copy of the tracked model taken at construction, so the average starts from its weights;
    :meth:`update` moves it ``1 - decay`` of the way to the tracked model's current weights.
    """

    def __init__(self, model: Any, decay: float) -> None:
        self.decay = float(decay)
        self.model = copy.deepcopy(model)

    def update(self, model: Any) -> None:
        import torch

        with torch.no_grad():
            current = model.state_dict()
            for name, averaged in self.model.state_dict().items():
                if averaged.is_floating_point():
                    averaged.lerp_(current[name], 1.0 - self.decay)
                else:
                    averaged.copy_(current[name])


def _continuable(folder: Path, **requested: Any) -> CheckpointInfo:
    """The sidecar of ``folder`` if a training with the ``requested`` sidecar fields may continue it; otherwise a
    ConfigurationError naming each field that differs."""
    saved = CheckpointInfo.read(folder)
    differ = [f"{name} {getattr(saved, name)!r} (asked {value!r})" for name, value in requested.items()
              if _as_saved(getattr(saved, name)) != _as_saved(value)]
    if differ:
        raise ConfigurationError(f"{folder}: cannot continue this checkpoint, it was trained with "
                                 f"{'; '.join(differ)}")
    if not (folder / "demos").is_dir():
        raise ConfigurationError(f"{folder}: cannot continue this checkpoint, its demos/ folder is missing")
    return saved


def _seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _as_saved(value: Any) -> Any:
    """``value`` as the sidecar reads it back (tuples become lists), so saved and asked fields compare equal."""
    return json.loads(json.dumps(value))
