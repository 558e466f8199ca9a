"""The task catalogue: which tasks each simulator offers, their step limits and observation layouts.

Importing this module is cheap (no simulator is imported), so the plugin's
registration hook and ``failbench list`` can read it.

Tasks belong to a *family* (pick, push, pull, stack, peg_insert, lift_peg).
Tasks of one family have the same semantics, success definition, ``env_state``
layout and scripted expert in every simulator that offers them; that is what
makes a ManiSkill → PyBullet transfer meaningful.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: The ``state`` vector (proprioception), identical for every task and simulator.
STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("qpos", 9),      # 7 arm joint angles (rad), then the two finger joints (m, 0 = closed, 0.04 = open)
    ("qvel", 9),      # their velocities (rad/s, m/s)
    ("tcp_pos", 3),   # tool centre point position in the robot base frame (m)
    ("tcp_quat", 4),  # tool centre point orientation in the base frame (w, x, y, z; x >= 0 when pointing down)
)

_POSE = (("pos", 3), ("quat", 4))


def _pose(name: str) -> tuple[tuple[str, int], ...]:
    return tuple((f"{name}_{part}", size) for part, size in _POSE)


@dataclass(frozen=True)
class Family:
    """What tasks of one family share: the ``env_state`` layout and the default control mode."""

    name: str
    env_state: tuple[tuple[str, int], ...]
    rotation: bool = False
    description: str = ""


FAMILIES: dict[str, Family] = {family.name: family for family in (
    Family("pick", (*_pose("cube"), ("goal_pos", 3)),
           description="grasp a 4 cm cube and bring it within 2.5 cm of a goal point, then hold still"),
    Family("push", (*_pose("cube"), ("goal_pos", 3)),
           description="push a 4 cm cube along the table into a 10 cm goal disc 20 cm in front of it"),
    Family("pull", (*_pose("cube"), ("goal_pos", 3)),
           description="pull a 4 cm cube along the table into a 10 cm goal disc 20 cm behind it"),
    Family("stack", (*_pose("cubeA"), *_pose("cubeB")),
           description="put cube A on cube B and let go; A must rest still on B"),
    Family("peg_insert", (*_pose("peg"), ("peg_half_size", 3), *_pose("hole"), ("hole_radius", 1)),
           rotation=True, description="pick up a peg and insert it sideways into the hole of a box"),
    Family("lift_peg", _pose("peg"), rotation=True,
           description="stand a peg lying on the table upright"),
)}


@dataclass(frozen=True)
class TaskSpec:
    """One registered task: ``simulator:name`` with its family and step limit (control steps at 20 Hz)."""

    simulator: str
    name: str
    family: str
    max_steps: int

    @property
    def env_id(self) -> str:
        return f"{self.simulator}:{self.name}"

    @property
    def summary(self) -> str:
        return f"{FAMILIES[self.family].description} ({self.max_steps} steps)"


TASKS: tuple[TaskSpec, ...] = (
    TaskSpec("maniskill", "PickCube-v1", "pick", 50),
    TaskSpec("maniskill", "PushCube-v1", "push", 50),
    TaskSpec("maniskill", "PullCube-v1", "pull", 50),
    TaskSpec("maniskill", "StackCube-v1", "stack", 50),
    TaskSpec("maniskill", "PegInsertionSide-v1", "peg_insert", 100),
    TaskSpec("maniskill", "LiftPegUpright-v1", "lift_peg", 50),
    TaskSpec("pybullet", "pick_cube", "pick", 50),
    TaskSpec("pybullet", "push_cube", "push", 50),
    TaskSpec("pybullet", "stack_cube", "stack", 50),
)


def split_observation(obs: dict[str, Any], family: str) -> dict[str, Any]:
    """The named parts of ``obs["state"]`` and ``obs["env_state"]`` (``tcp_pos``, ``cube_pos``, ...) for ``family``."""
    parts: dict[str, Any] = {}
    for key, layout in (("state", STATE_LAYOUT), ("env_state", FAMILIES[family].env_state)):
        start = 0
        for name, size in layout:
            parts[name] = obs[key][start:start + size]
            start += size
    return parts


def task_spec(simulator: str, name: str) -> TaskSpec:
    """The spec of ``simulator:name``; an unknown task raises an error listing the known ones."""
    for spec in TASKS:
        if spec.simulator == simulator and spec.name == name:
            return spec
    known = [spec.name for spec in TASKS if spec.simulator == simulator]
    raise ValueError(f"unknown {simulator} task {name!r}; known tasks: {', '.join(known)}")
