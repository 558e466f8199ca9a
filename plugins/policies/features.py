"""How failbench observations map to LeRobot features, for recording demonstrations and for acting.

A failbench observation (see :mod:`plugins.envs.convention`) becomes:

=====================  =================================  ==========================
observation key        LeRobot feature                    dataset dtype, shape
=====================  =================================  ==========================
``state``              ``observation.state``              float32 (25,)
``env_state``          ``observation.environment_state``  float32 (task dependent)
``rgb`` (image mode)   ``observation.image``              image (128, 128, 3)
the action             ``action``                         float32 (4,) or (7,)
=====================  =================================  ==========================

State-only policies (the default) read ``state`` and ``env_state``; image
policies read ``state`` and ``rgb`` (no privileged object poses). One module
holds this mapping so that what a policy was trained on and what it is fed
when acting cannot drift apart.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

ObsMode = Literal["state", "rgb"]
OBS_MODES: tuple[str, ...] = ("state", "rgb")
STATE, ENV_STATE, IMAGE, ACTION = ("observation.state", "observation.environment_state", "observation.image",
                                   "action")
#: The observation key each LeRobot observation feature is read from.
OBS_KEY: dict[str, str] = {STATE: "state", ENV_STATE: "env_state", IMAGE: "rgb"}


def observation_features(obs_mode: ObsMode) -> tuple[str, ...]:
    """The LeRobot observation features a policy of ``obs_mode`` reads."""
    if obs_mode not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {obs_mode!r}; use one of {OBS_MODES}")
    return (STATE, ENV_STATE) if obs_mode == "state" else (STATE, IMAGE)


def dataset_features(obs: dict[str, np.ndarray], action_dim: int, obs_mode: ObsMode) -> dict[str, dict[str, Any]]:
    """The LeRobot dataset feature spec for observations like ``obs`` and actions of ``action_dim`` values."""
    features: dict[str, dict[str, Any]] = {}
    for name in observation_features(obs_mode):
        value = _source(obs, name)
        if name == IMAGE:
            features[name] = {"dtype": "image", "shape": tuple(value.shape), "names": ["height", "width", "channels"]}
        else:
            features[name] = {"dtype": "float32", "shape": (value.shape[-1],), "names": None}
    features[ACTION] = {"dtype": "float32", "shape": (action_dim,), "names": None}
    return features


def dataset_columns(observations: dict[str, np.ndarray], actions: np.ndarray, obs_mode: ObsMode
                    ) -> dict[str, np.ndarray]:
    """Per-step columns (time first) of one episode, keyed by LeRobot feature."""
    columns = {name: _source(observations, name) for name in observation_features(obs_mode)}
    columns = {name: value if name == IMAGE else np.asarray(value, np.float32) for name, value in columns.items()}
    columns[ACTION] = np.asarray(actions, np.float32)
    return columns


def policy_inputs(obs: dict[str, np.ndarray], obs_mode: ObsMode) -> dict[str, np.ndarray]:
    """One observation as the float arrays a LeRobot policy reads (images channel-first in [0, 1])."""
    inputs = {}
    for name in observation_features(obs_mode):
        value = _source(obs, name)
        if name == IMAGE:
            inputs[name] = np.ascontiguousarray(np.moveaxis(np.asarray(value), -1, 0), np.float32) / 255.0
        else:
            inputs[name] = np.asarray(value, np.float32)
    return inputs


def _source(obs: dict[str, np.ndarray], feature: str) -> np.ndarray:
    key = OBS_KEY[feature]
    if key not in obs:
        hint = " (make the env with obs_mode='rgb')" if key == "rgb" else ""
        raise KeyError(f"feature {feature!r} needs observation key {key!r}, which the env does not give{hint}; "
                       f"it gives {sorted(obs)}")
    return obs[key]
