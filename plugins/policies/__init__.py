"""Built-in policy plugins: LeRobot ACT and Diffusion Policy adapters with embedding capture, and scripted experts.

This module stays light: the adapters are named as strings and imported only
when a policy is made. Every factory takes ``env=`` (the environment the
policy will act in: the scripted expert is built from it, learned policies
check their checkpoint's shapes against it). See
:mod:`plugins.policies.lerobot_policy` for what is recorded per call and per
step, and :mod:`plugins.policies.training` for ``failbench train-policy``.
"""

from __future__ import annotations

from harness.plugins import PluginSpec, hookimpl

_LEROBOT = ("torch", "lerobot")
_TRAINER = "plugins.policies.training:train_policy"


@hookimpl
def failbench_register_policies() -> list[PluginSpec]:
    return [
        PluginSpec("lerobot-act", "plugins.policies.lerobot_policy:ACTPolicyAdapter", dependencies=_LEROBOT,
                   trainer=_TRAINER,
                   summary="LeRobot ACT checkpoint (checkpoint=CKPT); deterministic, no sampled chunks"),
        PluginSpec("lerobot-diffusion", "plugins.policies.lerobot_policy:DiffusionPolicyAdapter",
                   dependencies=_LEROBOT, trainer=_TRAINER,
                   summary="LeRobot Diffusion Policy checkpoint (checkpoint=CKPT); samples=16 chunks per call"),
        PluginSpec("scripted", "plugins.policies.scripted:ScriptedPolicy",
                   summary="the env's scripted expert with Gaussian action noise (noise=0.0); identity encoder"),
    ]
