"""The ALOHA embodiment's convention: gym-aloha's two ViperX arms, their frame, camera and joint-space actions.

This is the second embodiment of :data:`plugins.envs.tasks.EMBODIMENTS`; the
observation keys, labels, injections and ``info`` entries are those of
:mod:`plugins.envs.convention`, the contents differ:

**Frame and units.** Poses are in gym-aloha's MuJoCo world frame: the table
top is z = 0, the two arm bases stand on it at x = -0.469 m (left arm) and
x = +0.469 m (right arm), y = 0.5 m; objects spawn around (0.1, 0.5) for the
right arm and (-0.15, 0.5) for the left one. Metres, quaternions (w, x, y, z)
in the identity's hemisphere. Control runs at 50 Hz: one ``step`` is 20 ms of
simulated time (ten 2 ms physics steps).

**Observation** (float32):

- ``state``: gym-aloha's ``agent_pos`` (:data:`plugins.envs.tasks.ALOHA_STATE_LAYOUT`):
  per arm, left then right, six joint angles (rad) and the gripper opening
  (0 = closed, 1 = open, from the finger position), 14 values in all.
- ``env_state``: object poses read from the MuJoCo physics: ``cube_pos, cube_quat``
  (transfer cube) or ``peg_pos, peg_quat, socket_pos, socket_quat`` (insertion).
- ``rgb`` (only with ``obs_mode="rgb"``): the ``top`` camera, 480×640×3 uint8 by
  default (``image_size=(height, width)`` to change it); no other camera is rendered.

**Action** (``control="joint_pos"``, 14 float32 in [-1, 1]): per arm, left then
right, six *absolute* joint-position targets, each mapped linearly from
[-1, 1] onto the joint's range (:data:`ARM_LOW` .. :data:`ARM_HIGH`, the
``ctrlrange`` of gym-aloha's position actuators), then the gripper target,
-1 = closed .. +1 = open. The Panda tasks instead move the tool centre point by
end-effector *deltas* relative to where it is: there a zero action means
"stay", here it drives every joint to the middle of its range, and "stay" is
the current joint positions (:func:`normalized_action` of the ``state``).
gym-aloha itself takes raw radians (outside [-1, 1] for the elbow's start
pose of 1.16 rad) and a gripper in [0, 1]; :func:`joint_command` converts.
"""

from __future__ import annotations

import numpy as np

from plugins.envs.tasks import EMBODIMENTS

#: Lower and upper joint limits (rad) of waist, shoulder, elbow, forearm roll, wrist angle and wrist rotate.
ARM_LOW = np.array([-3.14158, -1.85005, -1.76278, -3.14158, -1.8675, -3.14158])
ARM_HIGH = np.array([3.14158, 1.25664, 1.6057, 3.14158, 2.23402, 3.14158])
#: The action (and ``state``) entries of the left and the right gripper.
GRIPPER_DIMS: tuple[int, ...] = EMBODIMENTS["aloha"].gripper_dims
ACTION_SIZE = 14
CONTROL_FREQ = EMBODIMENTS["aloha"].control_freq
IMAGE_SIZE = (480, 640)
CAMERA = "top"

_LOW = np.concatenate([ARM_LOW, [0.0], ARM_LOW, [0.0]])
_HIGH = np.concatenate([ARM_HIGH, [1.0], ARM_HIGH, [1.0]])


def joint_command(action: np.ndarray) -> np.ndarray:
    """gym-aloha's action (radians, grippers in [0, 1]) for a convention ``action`` in [-1, 1]."""
    return _LOW + (np.asarray(action, dtype=np.float64) + 1.0) / 2.0 * (_HIGH - _LOW)


def normalized_action(command: np.ndarray) -> np.ndarray:
    """The convention action (float32, clipped to [-1, 1]) for gym-aloha joint targets ``command``.

    Applied to the ``state`` it gives the action that holds both arms where they are.
    """
    action = 2.0 * (np.asarray(command, dtype=np.float64) - _LOW) / (_HIGH - _LOW) - 1.0
    return np.clip(action, -1.0, 1.0).astype(np.float32)
