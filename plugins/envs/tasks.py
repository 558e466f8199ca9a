"""The task catalogue: which tasks each simulator offers, their step limits and observation layouts.

Importing this module is cheap (no simulator is imported), so the plugin's
registration hook and ``failbench list`` can read it.

Tasks belong to a *family* (pick, push, pull, stack, peg_insert, lift_peg on
the Panda; transfer_cube and insertion on ALOHA). Tasks of one family have the
same semantics, success definition, ``env_state`` layout and scripted expert
in every simulator that offers them; that is what makes a ManiSkill → PyBullet
transfer meaningful. Each of the 50 Meta-World tasks is its own family on the
Sawyer arm (``metaworld/pick-place`` for ``metaworld:pick-place-v3``), all with one
``env_state`` layout (:data:`METAWORLD_ENV_STATE`). Each family runs on one *embodiment* (:data:`EMBODIMENTS`),
which fixes the ``state`` layout, the control modes and their action sizes:
comparing across embodiments (Panda ↔ ALOHA) changes all three.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from plugins.envs import metaworld_tasks

#: The Panda ``state`` vector (proprioception), identical for every Panda task and simulator.
STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("qpos", 9),      # 7 arm joint angles (rad), then the two finger joints (m, 0 = closed, 0.04 = open)
    ("qvel", 9),      # their velocities (rad/s, m/s)
    ("tcp_pos", 3),   # tool centre point position in the robot base frame (m)
    ("tcp_quat", 4),  # tool centre point orientation in the base frame (w, x, y, z; x >= 0 when pointing down)
)

#: The ALOHA ``state``: gym-aloha's ``agent_pos``, per arm (left, then right) six joint angles and the gripper.
ALOHA_STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("qpos", 14),  # waist, shoulder, elbow, forearm roll, wrist angle, wrist rotate (rad), gripper (0 closed .. 1 open)
)

#: The Sawyer ``state`` of the Meta-World tasks: Meta-World's own proprioception.
SAWYER_STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("hand_pos", 3),  # end-effector position in Meta-World's world frame (m)
    ("gripper", 1),   # finger opening, the distance between the fingers / 0.1 m (0 closed .. 1 open)
)

_POSE = (("pos", 3), ("quat", 4))


@dataclass(frozen=True)
class Embodiment:
    """A robot: its proprioceptive ``state`` layout, its control modes and where the grippers sit in an action.

    ``controls`` maps each control mode to its action size; the first is the
    default (families with ``rotation`` default to ``ee_delta_pose``).
    ``gripper_dims`` index the action entries that command a gripper; the
    others command motion. ``control_freq`` is control steps per second.
    ``workspace_centre`` is where task objects sit, in the frame of the
    observations' positions (m): the scripted policy's identity encoder centres positions on it.
    """

    name: str
    state_layout: tuple[tuple[str, int], ...]
    controls: tuple[tuple[str, int], ...]
    gripper_dims: tuple[int, ...]
    control_freq: int
    description: str = ""
    workspace_centre: tuple[float, float, float] = (0.615, 0.0, 0.0)

    def action_size(self, control: str) -> int:
        """The action size under ``control``; an unknown mode raises an error listing this robot's modes."""
        sizes = dict(self.controls)
        if control not in sizes:
            raise ValueError(f"unknown control {control!r}; use one of {tuple(sizes)}")
        return sizes[control]


EMBODIMENTS: dict[str, Embodiment] = {robot.name: robot for robot in (
    Embodiment("panda", STATE_LAYOUT, (("ee_delta_pos", 4), ("ee_delta_pose", 7)), (-1,), 20,
               description="one 7-DoF Franka Panda, end-effector delta actions"),
    Embodiment("aloha", ALOHA_STATE_LAYOUT, (("joint_pos", 14),), (6, 13), 50,
               description="two 6-DoF ViperX arms (ALOHA), absolute joint-position actions"),
    Embodiment("sawyer", SAWYER_STATE_LAYOUT, (("ee_delta_pos", 4),), (3,), 80,
               description="one 7-DoF Sawyer arm (Meta-World), end-effector delta actions",
               workspace_centre=(0.0, 0.6, 0.0)),
)}


def _pose(name: str) -> tuple[tuple[str, int], ...]:
    return tuple((f"{name}_{part}", size) for part, size in _POSE)


@dataclass(frozen=True)
class Family:
    """What tasks of one family share: the ``env_state`` layout, the default control mode and the embodiment."""

    name: str
    env_state: tuple[tuple[str, int], ...]
    rotation: bool = False
    description: str = ""
    embodiment: str = "panda"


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
    Family("transfer_cube", _pose("cube"), embodiment="aloha",
           description="the right arm picks up a cube and hands it to the left arm"),
    Family("insertion", (*_pose("peg"), *_pose("socket")), embodiment="aloha",
           description="each arm picks up one part; the peg goes into the socket in mid-air"),
)}

#: The ``env_state`` of every Meta-World task: Meta-World's two object slots (zeros where a task has one object),
#: its goal, then the task's one-hot over the 50 tasks (:data:`plugins.envs.metaworld_tasks.TASK_NAMES`), which
#: conditions a multitask policy (LeRobot 0.4.4's ACT has no language input).
METAWORLD_ENV_STATE: tuple[tuple[str, int], ...] = (
    *_pose("object"), *_pose("object2"), ("goal_pos", 3), ("task_onehot", len(metaworld_tasks.TASK_NAMES)),
)
_METAWORLD_FAMILIES = {family.name: family for family in (
    Family(metaworld_tasks.family_name(task), METAWORLD_ENV_STATE, embodiment="sawyer",
           description=f"Meta-World's {task} on the Sawyer arm, its scripted expert and success test")
    for task in metaworld_tasks.TASK_NAMES)}
if set(_METAWORLD_FAMILIES) & set(FAMILIES):
    raise RuntimeError(f"Meta-World family names {sorted(set(_METAWORLD_FAMILIES) & set(FAMILIES))} collide with "
                       "failbench's own")
FAMILIES.update(_METAWORLD_FAMILIES)


@dataclass(frozen=True)
class TaskSpec:
    """One registered task: ``simulator:name`` with its family and step limit (control steps, see the embodiment)."""

    simulator: str
    name: str
    family: str
    max_steps: int

    @property
    def env_id(self) -> str:
        return f"{self.simulator}:{self.name}"

    @property
    def embodiment(self) -> Embodiment:
        return EMBODIMENTS[FAMILIES[self.family].embodiment]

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
    TaskSpec("pybullet", "pull_cube", "pull", 50),
    TaskSpec("pybullet", "stack_cube", "stack", 50),
    TaskSpec("aloha", "transfer_cube", "transfer_cube", 400),
    TaskSpec("aloha", "insertion", "insertion", 400),
    *(TaskSpec("metaworld", task, metaworld_tasks.family_name(task), metaworld_tasks.MAX_STEPS)
      for task in metaworld_tasks.TASK_NAMES),
)


def split_observation(obs: dict[str, Any], family: str) -> dict[str, Any]:
    """The named parts of ``obs["state"]`` and ``obs["env_state"]`` (``tcp_pos``, ``cube_pos``, ...) for ``family``."""
    parts: dict[str, Any] = {}
    state_layout = EMBODIMENTS[FAMILIES[family].embodiment].state_layout
    for key, layout in (("state", state_layout), ("env_state", FAMILIES[family].env_state)):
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
