"""Waypoint plans of the ALOHA experts: where each gripper should be, and how open, at which control step.

A plan is, per arm, a list of :class:`Keyframe` s (a step, a gripper position
and orientation in the world frame, a gripper opening in gym-aloha's units:
0 closed, 1 open); between two keyframes everything moves linearly
(:func:`pose_at`). The plans follow the scripted demonstrations of the
original ACT work (Zhao et al., 2023) in timing and geometry:

- **transfer cube**: the right arm reaches over the cube with its gripper
  tilted 60° down, descends, closes and carries the cube to a meeting point
  in the air, arriving from the right; the left arm, turned a quarter about x,
  comes in from the side, closes on the cube, the right arm lets go and both
  withdraw, the left one turning back to its start orientation.
- **insertion**: each arm picks up its part (left: the socket, right: the
  peg), both meet in the middle and the peg is pushed into the socket. The
  last push goes :data:`INSERT_PUSH` further in than in ACT: under MuJoCo 3
  the original depth leaves the peg short of the pin (reward 2, never 4).

Plans depend only on the objects' initial positions and the arms' start
poses, so the same layout gives the same plan.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from plugins.envs.geometry import quat_from_axis_angle, quat_multiply

OPEN, CLOSED = 1.0, 0.0
#: Where the two grippers meet for the hand-over (transfer) and the insertion, in the world frame (m).
TRANSFER_MEETING = np.array([0.0, 0.5, 0.25])
INSERTION_MEETING = np.array([0.0, 0.5, 0.15])
#: How much higher the right gripper holds the peg than the left one holds the socket (m).
PEG_LIFT = 0.00715
#: How much deeper (m, per arm) the final insertion pushes than ACT's plan.
INSERT_PUSH = 0.02
PLAN_STEPS = 400


@dataclass(frozen=True)
class Keyframe:
    """One gripper pose (position, quaternion w x y z) and opening, reached at control step ``step``."""

    step: int
    position: np.ndarray
    quat: np.ndarray
    gripper: float


ArmPlan = tuple[Keyframe, ...]
#: The start pose of one arm's gripper: position and quaternion.
Pose = tuple[np.ndarray, np.ndarray]


def pose_at(plan: ArmPlan, step: int) -> np.ndarray:
    """The gripper command of ``plan`` at ``step``: position (3), unit quaternion (4), opening (1)."""
    steps = [frame.step for frame in plan]
    index = int(np.clip(np.searchsorted(steps, step, side="right") - 1, 0, len(plan) - 2))
    before, after = plan[index], plan[index + 1]
    weight = float(np.clip((step - before.step) / (after.step - before.step), 0.0, 1.0))
    position = (1 - weight) * before.position + weight * after.position
    quat = (1 - weight) * before.quat + weight * after.quat
    gripper = (1 - weight) * before.gripper + weight * after.gripper
    return np.concatenate([position, quat / np.linalg.norm(quat), [gripper]])


def _tilted(start: np.ndarray, degrees: float) -> np.ndarray:
    """``start`` turned by ``degrees`` about the gripper's own y axis (pitching it down or up)."""
    return quat_multiply(start, quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(degrees)))


def transfer_cube_plan(objects: dict[str, np.ndarray], left: Pose, right: Pose) -> tuple[ArmPlan, ArmPlan]:
    """The (left, right) plans that hand the cube at ``objects["cube_pos"]`` from the right arm to the left."""
    cube, meet = objects["cube_pos"], TRANSFER_MEETING
    pick = _tilted(right[1], -60.0)
    receive = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(90.0))
    beside = meet + np.array([-0.1, 0.0, -0.02])
    holding = meet + np.array([0.02, 0.0, -0.02])
    left_plan = (
        Keyframe(0, left[0], left[1], CLOSED),
        Keyframe(100, beside, receive, OPEN),
        Keyframe(260, holding, receive, OPEN),
        Keyframe(310, holding, receive, CLOSED),
        Keyframe(360, beside, left[1], CLOSED),
        Keyframe(PLAN_STEPS, beside, left[1], CLOSED),
    )
    right_plan = (
        Keyframe(0, right[0], right[1], CLOSED),
        Keyframe(90, cube + np.array([0.0, 0.0, 0.08]), pick, OPEN),
        Keyframe(130, cube + np.array([0.0, 0.0, -0.015]), pick, OPEN),
        Keyframe(170, cube + np.array([0.0, 0.0, -0.015]), pick, CLOSED),
        Keyframe(200, meet + np.array([0.05, 0.0, 0.0]), pick, CLOSED),
        Keyframe(220, meet, pick, CLOSED),
        Keyframe(310, meet, pick, OPEN),
        Keyframe(360, meet + np.array([0.1, 0.0, 0.0]), pick, OPEN),
        Keyframe(PLAN_STEPS, meet + np.array([0.1, 0.0, 0.0]), pick, OPEN),
    )
    return left_plan, right_plan


def insertion_plan(objects: dict[str, np.ndarray], left: Pose, right: Pose) -> tuple[ArmPlan, ArmPlan]:
    """The (left, right) plans: the left arm brings the socket, the right arm the peg, and they join."""
    def pick_and_join(start: Pose, part: np.ndarray, tilt: float, side: float, lift: float) -> ArmPlan:
        """Grasp ``part`` from above, carry it to ``side`` (-1 left, +1 right) of the meeting point, push in."""
        quat = _tilted(start[1], tilt)
        grasp = part + np.array([0.0, 0.0, -0.03])
        joined = INSERTION_MEETING + np.array([side * (0.05 - INSERT_PUSH), 0.0, lift])
        return (
            Keyframe(0, start[0], start[1], CLOSED),
            Keyframe(120, part + np.array([0.0, 0.0, 0.08]), quat, OPEN),
            Keyframe(170, grasp, quat, OPEN),
            Keyframe(220, grasp, quat, CLOSED),
            Keyframe(285, INSERTION_MEETING + np.array([side * 0.1, 0.0, lift]), quat, CLOSED),
            Keyframe(340, joined, quat, CLOSED),
            Keyframe(PLAN_STEPS, joined, quat, CLOSED),
        )

    return (pick_and_join(left, objects["socket_pos"], 60.0, -1.0, 0.0),
            pick_and_join(right, objects["peg_pos"], -60.0, 1.0, PEG_LIFT))


PLANS: dict[str, Callable[[dict[str, np.ndarray], Pose, Pose], tuple[ArmPlan, ArmPlan]]] = {
    "transfer_cube": transfer_cube_plan,
    "insertion": insertion_plan,
}
