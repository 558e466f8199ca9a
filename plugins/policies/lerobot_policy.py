"""LeRobot ACT and Diffusion Policy as failbench policies, with their embeddings caught by forward hooks.

**Calls and steps.** A policy *call* predicts a chunk of actions from the
latest observation(s). In chunked execution the first ``exec_horizon``
actions are executed, one per env step, and the next call happens at the
step after; ACT by default instead calls at every step and executes the
temporal ensemble of the overlapping chunks (``exec_horizon`` 1). Calls are
therefore at steps 0, h, 2h, … (h = ``exec_horizon``), the convention
:mod:`harness.info.chunks` reads. Each call records one hidden feature per
chunk position and, for Diffusion, N sampled chunks. Per env step t, inside
call c at position k = t − start(c):

* ``state_emb[t]`` is computed from step t's own observation (history):
  ACT with ensembling records the encoder output of step t's call, Diffusion
  runs its observation encoder at every step, between calls too. Only
  chunked ACT holds the call's state embedding over the call (it computes
  none between calls);
* ``action_emb[t]`` = the hidden feature at chunk position k, the one that
  produced the action executed at step t (k = 0 with ensembling: the feature
  of the action step t's own call predicts for step t); ``latent[t]`` =
  ``action_emb[t]`` (SAFE's input);
* ``sampled_chunks[t]`` = the call's N chunks (N, H, A), held over the call;
  sample 0 is the executed one: ``actions[start(c) + k] == sampled_chunks[t][0, k]``.
  With ensembling the executed action is the ensemble instead:
  ``actions[t] = Σᵢ wᵢ chunk_sᵢ[t − sᵢ] / Σᵢ wᵢ`` over the calls sᵢ = max(0, t − H + 1), …, t,
  wᵢ = exp(−m·i), i = 0 the oldest (m = ``temporal_ensemble_coeff``; LeRobot's ``ACTTemporalEnsembler``).

Each adapter's :attr:`~harness.contracts.PolicyPlugin.embedding_rate` says
which of these applies, and every collected episode records it in its meta.

**ACT** (``lerobot-act``, hooks under ``policy.model``): state embedding = the
transformer encoder's output (tokens, 1, D) averaged over its tokens (latent,
robot state, env state or image tokens), D = ``dim_model``; action embedding
= the decoder output that feeds ``action_head`` (forward pre-hook), (chunk, D).
``temporal_ensemble_coeff`` (default 0.01, the ACT paper's evaluation
setting) turns ensembling on; ``temporal_ensemble_coeff=None`` gives chunked
execution with ``exec_horizon`` (default the checkpoint's ``n_action_steps``).
ACT is deterministic (zero latent at inference) and records no sampled
chunks, so sample-based detectors (STAC, FIPER) do not apply to it; with
``record_chunk=True`` it records its one predicted chunk (N = 1) for STAC-single.

**Diffusion** (``lerobot-diffusion``, hooks under ``policy.diffusion``): at
every step the observation history is encoded into the conditioning vector
``global_cond`` (``diffusion._prepare_global_conditioning``); the state
embedding is that vector (state-only), or the ``rgb_encoder`` output of the
current frame with images. Each call then denoises N chunks (``samples``,
default 16) conditioned on the same vector, with noise from a generator
seeded by the episode seed; action embedding = the output of
``unet.final_conv.0`` at the final denoising step for sample 0 (the velocity
field at the last integration step), (horizon, down_dims[0]), taken from the
current step on. Chunks span the whole remaining horizon,
H = horizon − n_obs_steps + 1, so consecutive calls overlap by H − h steps.

Observations are normalised once, as they arrive. Checkpoints are loaded
once per process (:func:`plugins.policies.checkpoints.load_checkpoint`);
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

#: The ACT paper's temporal-ensembling coefficient m (weights exp(−m·i), i = 0 the oldest prediction).
ACT_TEMPORAL_ENSEMBLE_COEFF = 0.01


@dataclass(frozen=True)
class CallRecord:
    """What one policy call produced: executed actions (h, A), state embedding, hidden features (h, D), chunks."""

    actions: np.ndarray
    state_emb: np.ndarray
    hidden: np.ndarray
    sampled_chunks: np.ndarray | None


class LeRobotPolicy(PolicyPlugin):
    """Shared part of the LeRobot adapters: loading, input checks, the per-call / per-step bookkeeping.

    Each observation is normalised as it arrives and the last
    ``n_obs_steps`` of them are kept (the first one repeated at the start of
    an episode, as LeRobot does), so a step between calls only normalises
    one observation and, if the adapter encodes every step, encodes the history.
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
        self._history: deque[dict[str, Any]] = deque(maxlen=int(self.config.n_obs_steps))
        self._call, self._position, self._record = None, 0, None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        import torch

        with torch.inference_mode():
            frame = self.loaded.preprocess({key: torch.from_numpy(value)
                                            for key, value in policy_inputs(obs, self.obs_mode).items()})
            while len(self._history) < self._history.maxlen - 1:
                self._history.append(frame)  # the first observation stands in for the missing past
            self._history.append(frame)
            frames = list(self._history)
            if self._call is None or self._position >= self.exec_horizon:
                self._call, self._position = self._predict(frames), 0
                state_emb = self._call.state_emb
            else:
                state_emb = self._state_emb_between_calls(frames, self._call)
        call, k = self._call, self._position
        self._position += 1
        self._record = StepRecord(call.actions[k], state_emb, call.hidden[k], latent=call.hidden[k],
                                  sampled_chunks=call.sampled_chunks)
        return call.actions[k]

    def last_record(self) -> StepRecord:
        if self._record is None:
            raise RuntimeError(f"{self.policy_id}: last_record() before the first act()")
        return self._record

    @abc.abstractmethod
    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        """One policy call from the last ``n_obs_steps`` normalised observations (oldest first, batch of 1)."""

    def _state_emb_between_calls(self, frames: list[dict[str, Any]], call: CallRecord) -> np.ndarray:
        """The state embedding of a step between calls; by default the call's, held (the model ran no encoder)."""
        return call.state_emb

    def _unnormalize(self, actions: Any) -> np.ndarray:
        return np.asarray(self.loaded.postprocess(actions), np.float32)


class ACTPolicyAdapter(LeRobotPolicy):
    """``lerobot-act``: a trained ACT checkpoint, temporally ensembled by default; see the module docstring.

    ``temporal_ensemble_coeff=None`` executes chunks instead, ``exec_horizon``
    steps of each (the checkpoint's ``n_action_steps`` by default); with
    ensembling the model is called at every step and ``exec_horizon`` is 1.
    """

    policy_id = "lerobot-act"

    def __init__(self, checkpoint: str | Path, *, env: Any = None, exec_horizon: int | None = None,
                 threads: int = 1, record_chunk: bool = False,
                 temporal_ensemble_coeff: float | None = ACT_TEMPORAL_ENSEMBLE_COEFF) -> None:
        if temporal_ensemble_coeff is not None and exec_horizon not in (None, 1):
            raise ValueError(f"exec_horizon={exec_horizon} needs chunked execution (temporal_ensemble_coeff=None): "
                             "temporal ensembling calls the model at every step")
        self.record_chunk = record_chunk
        self.temporal_ensemble_coeff = None if temporal_ensemble_coeff is None else float(temporal_ensemble_coeff)
        super().__init__(checkpoint, env=env, exec_horizon=1 if self.ensembling else exec_horizon, threads=threads)

    @property
    def chunk_length(self) -> int:
        return int(self.config.chunk_size)

    @property
    def ensembling(self) -> bool:
        """Whether actions are temporally ensembled (a call every step) rather than executed chunk by chunk."""
        return self.temporal_ensemble_coeff is not None

    @property
    def embedding_rate(self) -> dict[str, str]:
        if self.ensembling:
            return {"state_emb": "per step: encoder output of the step's own call",
                    "action_emb": f"per step: decoder feature at position 0 of the step's own call "
                                  f"(temporal ensembling, m={self.temporal_ensemble_coeff:g})"}
        h = self.exec_horizon
        return {"state_emb": f"per call (held over exec_horizon={h} steps)",
                "action_emb": f"per call (every {h} steps): decoder feature at the executed position"}

    def reset(self, seed: int) -> None:
        from lerobot.policies.act.modeling_act import ACTTemporalEnsembler

        super().reset(seed)
        self._ensembler = (ACTTemporalEnsembler(self.temporal_ensemble_coeff, self.chunk_length)
                           if self.ensembling else None)

    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        import torch

        model = self.loaded.model
        caught: dict[str, Any] = {}
        with _hooks((model.model.encoder, "output", lambda out: caught.setdefault("encoder", out)),
                    (model.model.action_head, "input", lambda args: caught.setdefault("decoder", args[0]))):
            chunk = self._unnormalize(model.predict_action_chunk(frames[-1]))[0]
        h = self.exec_horizon
        if self._ensembler is None:
            executed = chunk[:h]
        else:  # averaged in action units: the same as LeRobot's average of normalised actions (affine unnormaliser)
            executed = _numpy(self._ensembler.update(torch.from_numpy(chunk[None])))
        return CallRecord(executed, _numpy(caught["encoder"][:, 0].mean(0)), _numpy(caught["decoder"][0, :h]),
                          chunk[None] if self.record_chunk else None)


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

    @property
    def embedding_rate(self) -> dict[str, str]:
        state = ("rgb_encoder output of the step's frame" if self.obs_mode == "rgb"
                 else "global_cond of the step's observation history")
        return {"state_emb": f"per step: {state}",
                "action_emb": f"per call (every {self.exec_horizon} steps): last denoising pass, sample 0, "
                              f"at the executed position"}

    def _predict(self, frames: list[dict[str, Any]]) -> CallRecord:
        import torch

        model, config, n = self.loaded.model, self.config, self.samples
        global_cond, state = self._encode(frames)
        noise = torch.randn((n, config.horizon, config.output_features[ACTION].shape[0]), generator=self._generator)
        caught: dict[str, Any] = {}
        with _hooks((model.diffusion.unet.final_conv[0], "output", lambda out: caught.update(last=out))):
            chunks = model.diffusion.conditional_sample(n, global_cond=global_cond.expand(n, -1),
                                                        generator=self._generator, noise=noise)
        start, h = config.n_obs_steps - 1, self.exec_horizon
        sampled = self._unnormalize(chunks[:, start:start + self.chunk_length])
        hidden = caught["last"][0].transpose(0, 1)[start:start + h]  # the last denoising step's
        return CallRecord(sampled[0, :h], state, _numpy(hidden), sampled)

    def _state_emb_between_calls(self, frames: list[dict[str, Any]], call: CallRecord) -> np.ndarray:
        return self._encode(frames)[1]

    def _encode(self, frames: list[dict[str, Any]]) -> tuple[Any, np.ndarray]:
        """The conditioning vector ``global_cond`` (1, D) of the observation history, and the state embedding."""
        import torch

        if IMAGE in frames[0]:
            frames = [{**frame, "observation.images": frame[IMAGE].unsqueeze(1)} for frame in frames]  # 1 camera
        keys = [key for key in frames[0] if key.startswith("observation.") and key != IMAGE]
        batch = {key: torch.stack([frame[key] for frame in frames], dim=1) for key in keys}
        diffusion, caught = self.loaded.model.diffusion, {}
        hooks = [(diffusion.rgb_encoder, "output", lambda out: caught.setdefault("rgb", out))
                 ] if self.obs_mode == "rgb" else []
        with _hooks(*hooks):
            global_cond = diffusion._prepare_global_conditioning(batch)  # what generate_actions conditions on
        state = caught["rgb"][-1] if self.obs_mode == "rgb" else global_cond[0]  # rgb: (n_obs_steps, F), current last
        return global_cond, _numpy(state)


@contextmanager
def _hooks(*hooks: tuple[Any, str, Callable[[Any], Any]]) -> Iterator[None]:
    """Forward hooks for the duration of one call: ``(module, "output" | "input", catch)``.

    ``catch`` receives the module's output or its positional inputs; what it
    returns is ignored, so a hook never alters the model.
    """
    handles = []
    for module, what, catch in hooks:
        if what == "output":
            def hook(_module: Any, _args: Any, out: Any, catch: Callable[[Any], Any] = catch) -> None:
                catch(out)
            handles.append(module.register_forward_hook(hook))
        else:
            def pre_hook(_module: Any, args: Any, catch: Callable[[Any], Any] = catch) -> None:
                catch(args)
            handles.append(module.register_forward_pre_hook(pre_hook))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()


def _numpy(tensor: Any) -> np.ndarray:
    return tensor.detach().float().cpu().numpy()
