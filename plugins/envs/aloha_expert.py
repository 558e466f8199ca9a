"""The ALOHA scripted expert: rehearse the task's waypoint plan with mocap grippers, then replay the joint angles.

The joint-space tasks need joint targets, but their plans
(:mod:`plugins.envs.aloha_plans`) are gripper poses. gym-aloha ships each
scene's end-effector variant, in which both grippers are welded to mocap
bodies that follow a pose target; MuJoCo's constraint solver then acts as the
inverse kinematics. So, on the first ``act`` of an episode, the expert

1. reads the objects' poses from ``env_state`` and places them in the
   end-effector scene (arms at their start pose, as in the task);
2. drives the grippers through the plan for 400 steps, recording the arm joint
   angles after each step and the plan's gripper opening;
3. replays that trajectory as joint-position actions (normalised as in
   :mod:`plugins.envs.aloha_convention`), one per step.

This is how ACT recorded its simulated demonstrations. MuJoCo is imported
through :mod:`plugins.envs.aloha_sim`, which sets ``MUJOCO_GL`` first. The replay is open
loop after the first step: a knocked cube or a dropped peg is not chased, so
injected failures stay failures. Planning takes about half a second on one
core and is deterministic: the same first observation gives the same actions.

MuJoCo 3 fix: as loaded, the welds' ``torquescale`` (``eq_data[:, 10]``) is 1
and the grippers' orientation follows the mocap target too loosely for the
grasps (rewards stay at 0–2); :data:`WELD_TORQUESCALE` restores the tracking
the plans were made for.
"""

from __future__ import annotations

import numpy as np

from plugins.envs.aloha_convention import normalized_action
from plugins.envs.aloha_plans import PLAN_STEPS, PLANS, pose_at
from plugins.envs.aloha_sim import NoCameras
from plugins.envs.tasks import split_observation

WELD_TORQUESCALE = 3.75
_WELD_TORQUESCALE_INDEX = 10
#: Robot entries of ``qpos`` in both scenes (two arms of six joints and two fingers); the objects follow.
_ROBOT_QPOS = 16


def _end_effector_task(family: str) -> tuple[str, type]:
    """The end-effector scene's XML file and task class (without per-step cameras) of ``family``."""
    from gym_aloha.tasks import sim_end_effector

    tasks = {"transfer_cube": sim_end_effector.TransferCubeEndEffectorTask,
             "insertion": sim_end_effector.InsertionEndEffectorTask}
    return f"bimanual_viperx_end_effector_{family}.xml", type("Rehearsal", (NoCameras, tasks[family]), {})


class MocapRehearsal:
    """gym-aloha's end-effector scene of one task, for turning a gripper plan into a joint trajectory."""

    def __init__(self, family: str) -> None:
        from dm_control import mujoco
        from dm_control.rl.control import Environment
        from gym_aloha import constants

        if family not in PLANS:
            raise ValueError(f"no ALOHA plan for task family {family!r}; families: {', '.join(PLANS)}")
        self.family = family
        xml, task_class = _end_effector_task(family)
        self.physics = mujoco.Physics.from_xml_path(str(constants.ASSETS_DIR / xml))
        self.physics.model.eq_data[:, _WELD_TORQUESCALE_INDEX] = WELD_TORQUESCALE
        self.env = Environment(self.physics, task_class(), time_limit=float("inf"), control_timestep=constants.DT,
                               flat_observation=False)
        self._get_qpos = task_class.get_qpos

    def joint_trajectory(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The ``(400, 14)`` joint targets (radians, grippers 0..1) that carry out the plan for ``obs``'s layout."""
        self.env.reset()
        data = self.physics.data
        data.qpos[_ROBOT_QPOS:] = np.asarray(obs["env_state"], dtype=np.float64)  # each object's pos and quat
        self.physics.forward()
        start = [(data.mocap_pos[arm].copy(), data.mocap_quat[arm].copy()) for arm in (0, 1)]
        plans = PLANS[self.family](split_observation(obs, self.family), *start)
        trajectory = np.empty((PLAN_STEPS, 14))
        for step in range(PLAN_STEPS):
            left, right = (pose_at(plan, step) for plan in plans)
            self.env.step(np.concatenate([left, right]))
            trajectory[step] = self._get_qpos(self.physics)
            trajectory[step, [6, 13]] = left[-1], right[-1]
        return trajectory

    def close(self) -> None:
        self.physics.free()


class AlohaExpert:
    """The scripted expert of an ALOHA task: the policy interface of :mod:`harness.collect` (see the module doc)."""

    def __init__(self, family: str) -> None:
        self.family = family
        self._rehearsal = MocapRehearsal(family)
        self.reset(0)

    def reset(self, seed: int) -> None:
        """Start a new episode; the plan is made from the episode's first observation."""
        self._actions: np.ndarray | None = None
        self._t = 0

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self._actions is None:
            self._actions = np.stack([normalized_action(q) for q in self._rehearsal.joint_trajectory(obs)])
        action = self._actions[min(self._t, len(self._actions) - 1)]
        self._t += 1
        return action.copy()
