"""LeRobot ACT and Diffusion Policy as failbench policies, with their embeddings caught by forward hooks.

**Calls and steps.** A policy *call* predicts a chunk of actions from one
observation; the first ``exec_horizon`` actions are executed, one per env
step, and the next call happens at the step after. Calls are therefore at
steps 0, h, 2h, … (h = ``exec_horizon``), the convention
:mod:`harness.info.chunks` reads. Each call records one state embedding, one
hidden feature per chunk position and, for Diffusion, N sampled chunks. Per
env step t, inside call c at position k = t − start(c):

* ``state_emb[t]`` = the call's state embedding (held over the call: the
  policy saw no newer observation);
* ``action_emb[t]`` = the hidden feature at chunk position k, the one that
  produced the action executed at step t; ``latent[t]`` = ``action_emb[t]``
  (SAFE's input);
* ``sampled_chunks[t]`` = the call's N chunks (N, H, A), held over the call;
  sample 0 is the executed one: ``actions[start(c) + k] == sampled_chunks[t][0, k]``.

**ACT** (``lerobot-act``, hooks under ``policy.model``): state embedding = the
transformer encoder's output (tokens, 1, D) averaged over its tokens (latent,
robot state, env state or image tokens), D = ``dim_model``; action embedding
= the decoder output that feeds ``action_head`` (forward pre-hook), (chunk, D).
ACT is deterministic (zero latent at inference) and records no sampled
chunks, so sample-based detectors (STAC, FIPER) do not apply to it; with
``record_chunk=True`` it records its one predicted chunk (N = 1) for STAC-single.

**Diffusion** (``lerobot-diffusion``, hooks under ``policy.diffusion``): each
call denoises N chunks (``samples``, default 16) for the same observation
history, the observation repeated N times along the batch, with noise from a
generator seeded by the episode seed. State embedding = the conditioning
vector ``global_cond`` passed to ``unet`` (forward pre-hook, state-only), or
the ``rgb_encoder`` output of the current frame with images; action embedding
= the output of ``unet.final_conv.0`` at the final denoising step for sample 0
(the velocity field at the last integration step), (horizon, down_dims[0]),
taken from the current step on. Chunks span the whole remaining horizon,
H = horizon − n_obs_steps + 1, so consecutive calls overlap by H − h steps.

Checkpoints are loaded once per process (:func:`plugins.policies.checkpoints.load_checkpoint`);
torch runs with ``threads`` threads (1 by default: workers run side by side).
"""

from __future__ import annotations

import abc
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.contracts import PolicyPlugin, StepRecord
from plugins.policies.checkpoints import LoadedCheckpoint, load_checkpoint
from plugins.policies.features import ACTION, IMAGE, OBS_KEY, observation_features, policy_inputs


@dataclass(frozen=True)
class CallRecord:
    """What one policy call produced: executed actions (h, A), state embedding, hidden features (h, D), chunks."""

    actions: np.ndarray
    state_emb: np.ndarray
    hidden: np.ndarray
    sampled_chunks: np.ndarray | None


class LeRobotPolicy(PolicyPlugin):
    """Shared part of the LeRobot adapters: loading, input checks, the per-call / per-step bookkeeping.

    The last ``n_obs_steps`` observations are kept as they come (the first
    one repeated at the start of an episode) and normalised only when a call
    is due, so steps between calls cost next to nothing.
    """

    policy_id = ""

    def __init__(self, checkpoint: str | Path, *, env: Any = None, exec_horizon: int | None = None,
                 threads: int = 1) -> None:
        import torch

        torch.set_num_threads(threads)
        self.checkpoint = str(Path(checkpoint).resolve())
        self.loaded: LoadedCheckpoint = load_checkpoint(self.checkpoint)
        if self.loaded.info.policy != self.policy_id:
            raise ValueError(f"{checkpoint}: is a {self.loaded.info.policy} checkpoint, not {self.policy_id}")
        self.config = self.loaded.model.config
        self.obs_mode = self.loaded.info.obs_mode
        self.exec_horizon = int(exec_horizon or self.config.n_action_steps)
        if not 1 <= self.exec_horizon <= self.chunk_length:
            raise ValueError(f"{checkpoint}: exec_horizon must be in 1..{self.chunk_length}, got {self.exec_horizon}")
        if env is not None:
            self._check_env(env)
        self._call: CallRecord | None = None
        self._position = 0
        self._record: StepRecord | None = None
        self.reset(0)

    @property
    @abc.abstractmethod
    def chunk_length(self) -> int:
        """H, the number of actions one call predicts from the current step on."""

    def _check_env(self, env: Any) -> None:
        spaces = env.observation_space
        for feature in observation_features(self.obs_mode):
            key = OBS_KEY[feature]
            expected = tuple(self.config.input_features[feature].shape)
            given = spaces[key].shape if key in spaces.spaces else None
            if given is not None and feature == IMAGE:
                given = (given[2], given[0], given[1])
            if given != expected:
                raise ValueError(f"{self.checkpoint}: feature {feature!r} expects shape {expected}, but the env "
                                 f"gives {key!r} of shape {given} (trained on {self.loaded.info.env})")
        action = tuple(self.config.output_features[ACTION].shape)
        if tuple(env.action_space.shape) != action:
            raise ValueError(f"{self.checkpoint}: actions have shape {action}, the env takes {env.action_space.shape}")

    def reset(self, seed: int) -> None:
        import torch

        self._generator = torch.Generator().manual_seed(int(seed))
        self._history: deque[dict[str, np.ndarray]] = deque(maxlen=int(self.config.n_obs_steps))
        self._call, self._position, self._record = None, 0, None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        inputs = policy_inputs(obs, self.obs_mode)
        while len(self._history) < self._history.maxlen - 1:
            self._history.append(inputs)  # the first observation stands in for the missing past, as LeRobot does
        self._history.append(inputs)
        if self._call is None or self._position >= self.exec_horizon:
            import torch

            with torch.inference_mode():
                frames = [self.loaded.preprocess({key: torch.from_numpy(value) for key, value in frame.items()})
                          for frame in self._history]
                self._call, self._position = self._predict(frames), 0
        call, k = self._call, self._position
        self._position += 1
        self._record = StepRecord(call.actions[k], call.state_emb, call.hidden[k], latent=call.hidden[k],
                                  sampled_chunks=call.sampled_chunks)
        return call.actions[k]

    def last_record(self) -> StepRecord:
        if self._record is None:
            raise RuntimeError(f"{self.policy_id}: last_record() before the first act()")
        return self._record

    @abc.abstractmethod
    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        """One policy call from the last ``n_obs_steps`` normalised observations (oldest first, batch of 1)."""

    def _unnormalize(self, actions: Any) -> np.ndarray:
        return np.asarray(self.loaded.postprocess(actions), np.float32)


class ACTPolicyAdapter(LeRobotPolicy):
    """``lerobot-act``: a trained ACT checkpoint; see the module docstring for what is recorded."""

    policy_id = "lerobot-act"

    def __init__(self, checkpoint: str | Path, *, env: Any = None, exec_horizon: int | None = None,
                 threads: int = 1, record_chunk: bool = False) -> None:
        self.record_chunk = record_chunk
        super().__init__(checkpoint, env=env, exec_horizon=exec_horizon, threads=threads)

    @property
    def chunk_length(self) -> int:
        return int(self.config.chunk_size)

    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        model = self.loaded.model
        caught: dict[str, Any] = {}
        with _hooks((model.model.encoder, "output", lambda out: caught.setdefault("encoder", out)),
                    (model.model.action_head, "input", lambda args: caught.setdefault("decoder", args[0]))):
            chunk = model.predict_action_chunk(frames[-1])
        actions = self._unnormalize(chunk)[0]
        h = self.exec_horizon
        return CallRecord(actions[:h], _numpy(caught["encoder"][:, 0].mean(0)), _numpy(caught["decoder"][0, :h]),
                          actions[None] if self.record_chunk else None)


class DiffusionPolicyAdapter(LeRobotPolicy):
    """``lerobot-diffusion``: a trained Diffusion Policy checkpoint sampling ``samples`` chunks per call."""

    policy_id = "lerobot-diffusion"

    def __init__(self, checkpoint: str | Path, *, env: Any = None, exec_horizon: int | None = None,
                 threads: int = 1, samples: int = 16) -> None:
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        self.samples = int(samples)
        super().__init__(checkpoint, env=env, exec_horizon=exec_horizon, threads=threads)

    @property
    def chunk_length(self) -> int:
        return int(self.config.horizon - self.config.n_obs_steps + 1)

    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        import torch

        model, config, n = self.loaded.model, self.config, self.samples
        if IMAGE in frames[0]:
            frames = [{**frame, "observation.images": frame[IMAGE].unsqueeze(1)} for frame in frames]  # 1 camera
        keys = [key for key in frames[0] if key.startswith("observation.") and key != IMAGE]
        batch = {key: torch.stack([frame[key] for frame in frames], dim=1).repeat_interleave(n, dim=0) for key in keys}
        noise = torch.randn((n, config.horizon, config.output_features[ACTION].shape[0]), generator=self._generator)
        caught: dict[str, Any] = {}
        unet = model.diffusion.unet
        if self.obs_mode == "rgb":
            state_hook = (model.diffusion.rgb_encoder, "output", lambda out: caught.setdefault("state", out))
        else:
            state_hook = (unet, "kwargs", lambda kwargs: caught.setdefault("state", kwargs["global_cond"]))
        last_hook = (unet.final_conv[0], "output", lambda out: caught.update(last=out))  # keeps the last step's
        with _hooks(state_hook, last_hook), _widened_action_steps(config, self.chunk_length):
            chunks = model.diffusion.generate_actions(batch, noise=noise)
        sampled = self._unnormalize(chunks)
        start, h = config.n_obs_steps - 1, self.exec_horizon
        state = caught["state"]
        state = state.reshape(n, config.n_obs_steps, -1)[0, -1] if self.obs_mode == "rgb" else state[0]
        hidden = caught["last"][0].transpose(0, 1)[start:start + h]
        return CallRecord(sampled[0, :h], _numpy(state), _numpy(hidden), sampled)


@contextmanager
def _widened_action_steps(config: Any, steps: int) -> Iterator[None]:
    """``generate_actions`` returns ``config.n_action_steps`` actions; widen it to the whole remaining horizon."""
    trained = config.n_action_steps
    config.n_action_steps = steps
    try:
        yield
    finally:
        config.n_action_steps = trained


@contextmanager
def _hooks(*hooks: tuple[Any, str, Callable[[Any], Any]]) -> Iterator[None]:
    """Forward hooks for the duration of one call: ``(module, "output" | "input" | "kwargs", catch)``.

    ``catch`` receives the module's output, its positional inputs or its
    keyword inputs; what it returns is ignored, so a hook never alters the model.
    """
    handles = []
    for module, what, catch in hooks:
        if what == "output":
            def hook(_module: Any, _args: Any, out: Any, catch: Callable[[Any], Any] = catch) -> None:
                catch(out)
            handles.append(module.register_forward_hook(hook))
        elif what == "input":
            def pre_hook(_module: Any, args: Any, catch: Callable[[Any], Any] = catch) -> None:
                catch(args)
            handles.append(module.register_forward_pre_hook(pre_hook))
        else:
            def kwargs_hook(_module: Any, _args: Any, kwargs: Any, catch: Callable[[Any], Any] = catch) -> None:
                catch(kwargs)
            handles.append(module.register_forward_pre_hook(kwargs_hook, with_kwargs=True))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


def _numpy(tensor: Any) -> np.ndarray:
    return tensor.detach().float().cpu().numpy()
