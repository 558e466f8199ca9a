"""PyBullet tasks: the Panda of ``pybullet_data`` on a table, with ManiSkill's task layouts and success tests.

The scene mirrors ManiSkill's tabletop: the robot base sits on the table top at
x = -0.615 m from the table centre, objects spawn around the centre with the
same distributions, and each task's success test is a transcription of its
ManiSkill counterpart (see :func:`_pick_success` and friends). Physics runs at
240 Hz, 12 substeps per 20 Hz control step; the arm follows the convention's
end-effector target through PyBullet's damped-least-squares IK.

Each env owns one ``DIRECT`` physics client. The scene is built once; a reset
restores the saved initial state and places objects from the episode seed, so
episodes are bitwise reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from harness.contracts import EnvPlugin
from plugins.envs.convention import (
    CONTROL_FREQ,
    IMAGE_SIZE,
    POS_SCALE,
    ROT_SCALE,
    Control,
    FailbenchEnv,
    Simulation,
    make_failbench_env,
)
from plugins.envs.randomization import RandomizationSample
from plugins.envs.tasks import TaskSpec, task_spec

TABLE_Z = 0.625
BASE_POS = np.array([-0.615, 0.0, TABLE_Z])
SIM_FREQ = 240
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
TCP_LINK = 11
REST_QPOS = np.array([0.0, np.pi / 8, 0.0, -5 * np.pi / 8, 0.0, 3 * np.pi / 4, np.pi / 4])
ARM_FORCES = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: PD position gain of the arm motors: a full-scale action moves the TCP about 3 cm per step, as in ManiSkill.
ARM_POSITION_GAIN = 0.03
FINGER_FORCE = 40.0
FINGER_RANGE = (-0.01, 0.04)
CUBE_HALF = 0.02
CUBE_MASS = 0.064
OBJECT_FRICTION = 0.5
GOAL_THRESH = 0.025
GOAL_RADIUS = 0.1
CAMERA_EYE = np.array([0.3, 0.0, 0.6])
CAMERA_TARGET = np.array([-0.1, 0.0, 0.1])


class PyBulletPlugin(EnvPlugin):
    """Builds ``pybullet:<task>`` environments (see :mod:`plugins.envs.convention` for options)."""

    def make(self, task: str, *, seed: int, **options: Any) -> FailbenchEnv:
        return make_failbench_env(PyBulletSimulation, task_spec("pybullet", task), seed=seed, **options)


class PyBulletSimulation(Simulation):
    """One PyBullet scene for a pick, push, pull or stack task."""

    def __init__(self, task: TaskSpec, *, control: Control, rgb: bool) -> None:
        self.task, self.control, self.rgb = task, control, rgb
        self._family = _FAMILIES[task.family]
        self.client = BulletClient(connection_mode=pybullet.DIRECT)
        c = self.client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.setTimeStep(1.0 / SIM_FREQ)
        c.setGravity(0, 0, -9.81)
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        c.loadURDF("table/table.urdf", [0, 0, 0], useFixedBase=True)
        self.robot = c.loadURDF("franka_panda/panda.urdf", BASE_POS.tolist(), useFixedBase=True,
                                flags=pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT)
        limits = [c.getJointInfo(self.robot, j)[8:10] for j in ARM_JOINTS]
        self._lower, self._upper = (np.array(v) for v in zip(*limits))
        for joint in FINGER_JOINTS:
            c.changeDynamics(self.robot, joint, lateralFriction=1.0)
        self.objects = {name: _cube(c, color) for name, color in self._family.objects}
        self.goals = {name: _goal_marker(c, shape) for name, shape in self._family.goals}
        self._nominal = {name: c.getDynamicsInfo(body, -1) for name, body in self.objects.items()}
        self._initial_state = c.saveState()
        self._camera_eye = CAMERA_EYE
        self._grip_scale = 1.0
        self._gripper_target = FINGER_RANGE[1]

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int, randomization: RandomizationSample) -> None:
        c = self.client
        c.restoreState(self._initial_state)
        self._forget_contacts()
        rng = np.random.default_rng(seed)
        qpos = REST_QPOS + rng.normal(0.0, 0.02, 7)
        for joint, value in zip(ARM_JOINTS, qpos):
            c.resetJointState(self.robot, joint, value)
        for joint in FINGER_JOINTS:
            c.resetJointState(self.robot, joint, FINGER_RANGE[1])
        self._rest = qpos
        layout = self._family.spawn(rng)
        shift = np.array([*randomization.layout_shift, 0.0])
        for name, (pos, yaw) in layout.items():
            body = self.objects.get(name, self.goals.get(name))
            quat = pybullet.getQuaternionFromEuler([0, 0, yaw])
            c.resetBasePositionAndOrientation(body, _to_world_table(pos + shift), quat)
        for name, body in self.objects.items():
            nominal = self._nominal[name]
            c.changeDynamics(body, -1, mass=nominal[0] * randomization.mass_scale,
                             lateralFriction=OBJECT_FRICTION * randomization.friction_scale,
                             linearDamping=0.04 if randomization.damping is None else randomization.damping,
                             angularDamping=0.04 if randomization.damping is None else randomization.damping)
        self._camera_eye = CAMERA_EYE + randomization.camera_shift
        self._grip_scale = 1.0
        self._gripper_target = FINGER_RANGE[1]
        self._hold(qpos)

    def _forget_contacts(self) -> None:
        """Drop cached contacts, whose warm-start impulses would otherwise carry over into the next episode."""
        for index, body in enumerate(self.objects.values()):
            self.client.resetBasePositionAndOrientation(body, [10.0 * (index + 1), 10.0, 10.0], [0, 0, 0, 1])
        self.client.performCollisionDetection()

    def step(self, action: np.ndarray) -> None:
        c = self.client
        tcp_pos, tcp_quat = self._tcp()
        target_pos = tcp_pos + POS_SCALE * action[:3]
        target_quat = tcp_quat
        if self.control == "ee_delta_pose":
            rotation = c.getQuaternionFromAxisAngle(*_axis_angle(ROT_SCALE * action[3:6]))
            target_quat = np.array(c.multiplyTransforms([0, 0, 0], rotation, [0, 0, 0], tcp_quat)[1])
        qpos = c.calculateInverseKinematics(
            self.robot, TCP_LINK, _to_world(target_pos).tolist(), target_quat.tolist(),
            lowerLimits=self._lower.tolist(), upperLimits=self._upper.tolist(),
            jointRanges=(self._upper - self._lower).tolist(), restPoses=[*self._rest, 0.04, 0.04],
            maxNumIterations=50, residualThreshold=1e-4)
        low, high = FINGER_RANGE
        self._gripper_target = low + (float(action[-1]) + 1.0) / 2.0 * (high - low)
        self._hold(np.asarray(qpos[:7]))
        for _ in range(SIM_FREQ // CONTROL_FREQ):
            c.stepSimulation()

    def _hold(self, qpos: np.ndarray) -> None:
        c = self.client
        c.setJointMotorControlArray(self.robot, ARM_JOINTS, pybullet.POSITION_CONTROL,
                                    targetPositions=qpos.tolist(), forces=ARM_FORCES.tolist(),
                                    positionGains=[ARM_POSITION_GAIN] * 7)
        c.setJointMotorControlArray(self.robot, FINGER_JOINTS, pybullet.POSITION_CONTROL,
                                    targetPositions=[self._gripper_target] * 2,
                                    forces=[FINGER_FORCE * self._grip_scale] * 2)

    # -- state ----------------------------------------------------------------------------------
    def robot_state(self) -> dict[str, np.ndarray]:
        joints = self.client.getJointStates(self.robot, [*ARM_JOINTS, *FINGER_JOINTS])
        tcp_pos, tcp_quat = self._tcp()
        return {"qpos": np.array([j[0] for j in joints]), "qvel": np.array([j[1] for j in joints]),
                "tcp_pos": tcp_pos, "tcp_quat": _wxyz(tcp_quat)}

    def task_state(self) -> dict[str, np.ndarray]:
        state: dict[str, np.ndarray] = {}
        for name, body in {**self.objects, **self.goals}.items():
            pos, quat = self._pose(body)
            state[f"{name}_pos"] = pos
            state[f"{name}_quat"] = _wxyz(quat)
        return state

    def success(self) -> bool:
        return bool(self._family.success(self))

    def is_grasping(self) -> bool:
        return self.holds(self.objects[self._family.objects[0][0]])

    def holds(self, body: int, min_force: float = 0.5) -> bool:
        """Whether both fingers press on ``body``."""
        return all(any(point[9] > min_force for point in
                       self.client.getContactPoints(self.robot, body, linkIndexA=finger))
                   for finger in FINGER_JOINTS)

    def displace_object(self, delta: np.ndarray) -> None:
        body = self.objects[self._family.objects[0][0]]
        pos, quat = self.client.getBasePositionAndOrientation(body)
        self.client.resetBasePositionAndOrientation(body, (np.array(pos) + delta).tolist(), quat)
        self.client.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])

    def set_grip_force_scale(self, scale: float) -> None:
        self._grip_scale = float(scale)
        self.client.setJointMotorControlArray(self.robot, FINGER_JOINTS, pybullet.POSITION_CONTROL,
                                              targetPositions=[self._gripper_target] * 2,
                                              forces=[FINGER_FORCE * self._grip_scale] * 2)

    def render(self) -> np.ndarray:
        c = self.client
        view = c.computeViewMatrix(_to_world_table(self._camera_eye), _to_world_table(CAMERA_TARGET), [0, 0, 1])
        projection = c.computeProjectionMatrixFOV(90.0, 1.0, 0.01, 10.0)
        _, _, rgba, _, _ = c.getCameraImage(IMAGE_SIZE, IMAGE_SIZE, view, projection,
                                            renderer=pybullet.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(IMAGE_SIZE, IMAGE_SIZE, 4)[..., :3].copy()

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    # -- helpers --------------------------------------------------------------------------------
    def _tcp(self) -> tuple[np.ndarray, np.ndarray]:
        link = self.client.getLinkState(self.robot, TCP_LINK, computeForwardKinematics=True)
        return np.array(link[4]) - BASE_POS, np.array(link[5])

    def _pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        pos, quat = self.client.getBasePositionAndOrientation(body)
        return np.array(pos) - BASE_POS, np.array(quat)

    def velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        linear, angular = self.client.getBaseVelocity(body)
        return np.array(linear), np.array(angular)

    def arm_qvel(self) -> np.ndarray:
        return np.array([j[1] for j in self.client.getJointStates(self.robot, ARM_JOINTS)])


# -- the tasks: spawn distributions and success tests, as in ManiSkill ----------------------------
class _Family:
    def __init__(self, objects: tuple[tuple[str, tuple[float, ...]], ...], goals: tuple[tuple[str, str], ...],
                 spawn: Callable[[np.random.Generator], dict[str, tuple[np.ndarray, float]]],
                 success: Callable[[PyBulletSimulation], bool]) -> None:
        self.objects, self.goals, self.spawn, self.success = objects, goals, spawn, success


def _xy(rng: np.random.Generator, half: float = 0.1) -> np.ndarray:
    return rng.uniform(-half, half, 2)


def _pick_spawn(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]]:
    cube = np.array([*_xy(rng), CUBE_HALF])
    goal = np.array([*_xy(rng), rng.uniform(0.0, 0.3) + CUBE_HALF])
    return {"cube": (cube, rng.uniform(0, 2 * np.pi)), "goal": (goal, 0.0)}


def _pick_success(sim: PyBulletSimulation) -> bool:
    cube, _ = sim._pose(sim.objects["cube"])
    goal, _ = sim._pose(sim.goals["goal"])
    return np.linalg.norm(goal - cube) <= GOAL_THRESH and np.max(np.abs(sim.arm_qvel())) <= 0.2


def _slide_spawn(direction: float) -> Callable[[np.random.Generator], dict[str, tuple[np.ndarray, float]]]:
    """A cube with its goal disc 0.1 m + the disc radius in front of it (push, +1) or behind it (pull, -1)."""
    def spawn(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]]:
        cube = np.array([*_xy(rng), CUBE_HALF])
        goal = cube + np.array([direction * (0.1 + GOAL_RADIUS), 0.0, 1e-3 - CUBE_HALF])
        return {"cube": (cube, 0.0), "goal": (goal, 0.0)}
    return spawn


def _slide_success(sim: PyBulletSimulation) -> bool:
    cube, _ = sim._pose(sim.objects["cube"])
    goal, _ = sim._pose(sim.goals["goal"])
    return np.linalg.norm(cube[:2] - goal[:2]) < GOAL_RADIUS and cube[2] < CUBE_HALF + 5e-3


def _stack_spawn(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]]:
    centre = _xy(rng)
    radius = np.hypot(CUBE_HALF, CUBE_HALF) + 0.001
    a = centre + rng.uniform([-0.1, -0.2], [0.1, 0.2])
    b = a
    while np.linalg.norm(b - a) < 2 * radius:
        b = centre + rng.uniform([-0.1, -0.2], [0.1, 0.2])
    return {"cubeA": (np.array([*a, CUBE_HALF]), rng.uniform(0, 2 * np.pi)),
            "cubeB": (np.array([*b, CUBE_HALF]), rng.uniform(0, 2 * np.pi))}


def _stack_success(sim: PyBulletSimulation) -> bool:
    a, b = (sim._pose(sim.objects[name])[0] for name in ("cubeA", "cubeB"))
    offset = a - b
    on_top = (np.linalg.norm(offset[:2]) <= np.hypot(CUBE_HALF, CUBE_HALF) + 0.005
              and abs(offset[2] - 2 * CUBE_HALF) <= 0.005)
    linear, angular = sim.velocity(sim.objects["cubeA"])
    static = np.linalg.norm(linear) <= 1e-2 and np.linalg.norm(angular) <= 0.5
    return bool(on_top and static and not sim.holds(sim.objects["cubeA"]))


_RED, _BLUE, _GREEN = (1.0, 0.0, 0.0, 1.0), (0.05, 0.16, 0.63, 1.0), (0.0, 1.0, 0.0, 1.0)
_FAMILIES: dict[str, _Family] = {
    "pick": _Family((("cube", _RED),), (("goal", "sphere"),), _pick_spawn, _pick_success),
    "push": _Family((("cube", _BLUE),), (("goal", "disc"),), _slide_spawn(1.0), _slide_success),
    "pull": _Family((("cube", _BLUE),), (("goal", "disc"),), _slide_spawn(-1.0), _slide_success),
    "stack": _Family((("cubeA", _RED), ("cubeB", _GREEN)), (), _stack_spawn, _stack_success),
}


def _cube(c: BulletClient, color: tuple[float, ...]) -> int:
    half = [CUBE_HALF] * 3
    body = c.createMultiBody(CUBE_MASS, c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half),
                             c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=color),
                             basePosition=[0, 0, TABLE_Z + CUBE_HALF])
    c.changeDynamics(body, -1, lateralFriction=OBJECT_FRICTION, spinningFriction=0.001, rollingFriction=0.0,
                     activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING)
    return body


def _goal_marker(c: BulletClient, shape: str) -> int:
    if shape == "sphere":
        visual = c.createVisualShape(pybullet.GEOM_SPHERE, radius=GOAL_THRESH, rgbaColor=[0, 1, 0, 0.5])
    else:
        visual = c.createVisualShape(pybullet.GEOM_CYLINDER, radius=GOAL_RADIUS, length=1e-4, rgbaColor=[1, 0, 0, 1])
    return c.createMultiBody(0.0, -1, visual, basePosition=[0, 0, TABLE_Z])


def _to_world(pos_in_base: np.ndarray) -> np.ndarray:
    return np.asarray(pos_in_base) + BASE_POS


def _to_world_table(pos_in_table: np.ndarray) -> list[float]:
    """World coordinates of a point given in ManiSkill's table frame (origin at the table top's centre)."""
    return (np.asarray(pos_in_table) + np.array([0.0, 0.0, TABLE_Z])).tolist()



def _wxyz(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return np.array([w, x, y, z])


def _axis_angle(rotvec: np.ndarray) -> tuple[list[float], float]:
    angle = float(np.linalg.norm(rotvec))
    return ([1.0, 0.0, 0.0], 0.0) if angle < 1e-12 else ((rotvec / angle).tolist(), angle)
