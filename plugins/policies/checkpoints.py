"""LeRobot policy configurations sized for two CPU cores, and the checkpoint folder format failbench writes.

A checkpoint folder holds what LeRobot itself saves, plus one sidecar::

    CKPT/config.json                     the policy config (lerobot's PreTrainedConfig)
    CKPT/model.safetensors               the weights
    CKPT/policy_preprocessor.json        + *.safetensors: the normaliser with the demonstrations' statistics
    CKPT/policy_postprocessor.json       + *.safetensors: the action unnormaliser
    CKPT/failbench_policy.json           policy id, env, obs mode, training facts (demos, steps, seed, loss)
    CKPT/optimizer_state.pt              the optimizer's state, for ``train-policy --continue-from``
    CKPT/training_weights.safetensors    with ``--ema-decay`` only: the raw weights (model.safetensors holds
                                         their moving average), for ``--continue-from``
    CKPT/demos/                          the LeRobotDataset v3.0 of expert demonstrations it was trained on

Default sizes (from measurements on the 2-core machine): ACT dim_model 256,
dim_feedforward 1024, chunk 20, 10 steps executed per call in chunked execution
(the adapter ensembles temporally by default); Diffusion
down_dims (64, 128, 256), horizon 16, 2 observation steps, 8 steps executed
per call, DDIM with 10 inference steps. Any config field can be overridden.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plugins.policies.features import ACTION, ObsMode

SIDECAR = "failbench_policy.json"
FORMAT = "failbench.policy-checkpoint"
#: Registered policy id -> (lerobot policy type, small default config fields).
ARCHITECTURES: dict[str, tuple[str, dict[str, Any]]] = {
    "lerobot-act": ("act", {"chunk_size": 20, "n_action_steps": 10, "dim_model": 256, "dim_feedforward": 1024,
                            "pretrained_backbone_weights": None, "optimizer_lr": 1e-4}),
    "lerobot-diffusion": ("diffusion", {"horizon": 16, "n_obs_steps": 2, "n_action_steps": 8,
                                        "down_dims": (64, 128, 256), "noise_scheduler_type": "DDIM",
                                        "num_inference_steps": 10, "pretrained_backbone_weights": None}),
}


@dataclass(frozen=True)
class CheckpointInfo:
    """The sidecar of a checkpoint: what was trained, on what, and how.

    ``env`` is the env id of the demonstrations, or the env ids joined by ``,`` for a multitask policy
    (:attr:`envs` splits them).
    """

    policy: str
    env: str
    obs_mode: ObsMode
    demos: int
    demo_frames: int
    steps: int
    batch_size: int
    seed: int
    final_loss: float
    overrides: dict[str, Any] = field(default_factory=dict)
    #: For a checkpoint trained further: the checkpoint it continued, its steps and whether its optimizer
    #: state was restored (``steps`` above is then the total). None for one trained from scratch.
    continued_from: dict[str, Any] | None = None
    #: The noise on the expert's executed actions while its demonstrations were recorded
    #: (:class:`plugins.policies.demo_noise.DemoNoise`'s fields); None for clean demonstrations.
    demo_noise: dict[str, float] | None = None
    #: The decay of the weights' moving average saved as the weights; None when the last step's weights are.
    ema_decay: float | None = None

    @property
    def envs(self) -> list[str]:
        """The env ids the policy was trained on (one for a single-task policy)."""
        return self.env.split(",")

    def write(self, folder: Path) -> None:
        (folder / SIDECAR).write_text(json.dumps({"format": FORMAT, **self.__dict__}, indent=1))

    @classmethod
    def read(cls, folder: str | Path) -> CheckpointInfo:
        path = Path(folder) / SIDECAR
        if not path.exists():
            raise FileNotFoundError(f"{folder}: not a failbench policy checkpoint (no {SIDECAR}); "
                                    "train one with `failbench train-policy`")
        data = json.loads(path.read_text())
        if data.pop("format", None) != FORMAT:
            raise ValueError(f"{path}: format is not {FORMAT!r}")
        return cls(**data)


def policy_type(policy_id: str) -> str:
    """LeRobot's policy type (``act``, ``diffusion``) of a registered policy id."""
    if policy_id not in ARCHITECTURES:
        raise ValueError(f"{policy_id!r} is not a trainable LeRobot policy; choose one of {sorted(ARCHITECTURES)}")
    return ARCHITECTURES[policy_id][0]


def make_config(policy_id: str, dataset_features: dict[str, dict[str, Any]], **overrides: Any) -> Any:
    """A LeRobot config for ``policy_id`` with failbench's small defaults, ``overrides`` and the dataset's features."""
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.factory import get_policy_class

    kind = policy_type(policy_id)
    config_class = get_policy_class(kind).config_class
    known = set(config_class.__dataclass_fields__)
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"{policy_id}: unknown config field(s) {unknown}; see {config_class.__module__}")
    features = dataset_to_policy_features(dataset_features)
    fields = {**ARCHITECTURES[policy_id][1], **overrides}
    fields = {key: tuple(value) if isinstance(value, list) else value for key, value in fields.items()}
    return config_class(device="cpu", push_to_hub=False,
                        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
                        output_features={ACTION: features[ACTION]}, **fields)


@dataclass
class LoadedCheckpoint:
    """A policy network in eval mode with its normaliser (``preprocess``) and unnormaliser (``postprocess``)."""

    info: CheckpointInfo
    model: Any
    preprocess: Any
    postprocess: Any


@functools.lru_cache(maxsize=4)
def load_checkpoint(folder: str) -> LoadedCheckpoint:
    """Load a checkpoint (cached per process, so a worker loads each checkpoint once for all its episodes)."""
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    info = CheckpointInfo.read(folder)
    model = get_policy_class(policy_type(info.policy)).from_pretrained(folder, local_files_only=True)
    model.config.device = "cpu"
    model.eval()
    preprocess, postprocess = make_pre_post_processors(model.config, pretrained_path=folder)
    return LoadedCheckpoint(info, model, preprocess, postprocess)
