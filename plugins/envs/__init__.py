"""Built-in environment plugins: ManiSkill3, PyBullet, ALOHA (gym-aloha) and Meta-World tasks under one convention.

This module stays light: the simulator adapters are named as strings and
imported only when an environment is made. See :mod:`plugins.envs.convention`
for the convention and :mod:`plugins.envs.tasks` for the catalogue.
"""

from __future__ import annotations

from harness.plugins import PluginSpec, hookimpl
from plugins.envs.tasks import TASKS

_TARGETS = {
    "maniskill": ("plugins.envs.maniskill_sim:ManiSkillPlugin", ("mani_skill", "sapien")),
    "pybullet": ("plugins.envs.pybullet_sim:PyBulletPlugin", ("pybullet", "pybullet_data")),
    "aloha": ("plugins.envs.aloha_sim:AlohaPlugin", ("gym_aloha", "dm_control", "mujoco")),
    "metaworld": ("plugins.envs.metaworld_sim:MetaWorldPlugin", ("metaworld", "mujoco")),
}


@hookimpl
def failbench_register_envs() -> list[PluginSpec]:
    return [PluginSpec(spec.env_id, _TARGETS[spec.simulator][0], dependencies=_TARGETS[spec.simulator][1],
                       summary=spec.summary) for spec in TASKS]
