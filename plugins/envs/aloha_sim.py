"""ALOHA tasks (``aloha:transfer_cube``, ``aloha:insertion``): gym-aloha's bimanual ViperX scenes behind failbench.

Each env builds gym-aloha's joint-space MuJoCo scene and task class in a
dm_control ``control.Environment`` (50 Hz, as gym-aloha does), but reads the
observation itself: gym-aloha's gym wrapper renders three 480×640 cameras on
every step and has no state mode, so this adapter asks its task for no images,
reads ``agent_pos`` and the object poses from the physics, and renders the
``top`` camera only when the observation includes it (or ``render()`` is
called). Success is gym-aloha's own: the task reward equals 4 (cube held by
the left gripper off the table; peg touching the socket's pin).

Object poses are drawn as gym-aloha draws them (``sample_box_pose`` /
``sample_insertion_pose`` with the episode's simulator seed), so episodes are
reproducible. The convention (frame, 14-d joint-position actions in [-1, 1])
is in :mod:`plugins.envs.aloha_convention`; the scripted expert in
:mod:`plugins.envs.aloha_expert`. ``MUJOCO_GL`` defaults to ``egl`` (headless
rendering with Mesa) unless set before MuJoCo is imported.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: headless rendering through Mesa's EGL

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from dm_control import mujoco
from dm_control.rl.control import Environment as ControlEnvironment
from gym_aloha import constants
from gym_aloha.tasks import sim as aloha_tasks
from gym_aloha.utils import sample_box_pose, sample_insertion_pose

from harness.contracts import EnvPlugin
from plugins.envs.aloha_convention import (
    CAMERA,
    GRIPPER_DIMS,
    IMAGE_SIZE,
    joint_command,
    normalized_action,
)
from plugins.envs.convention import Control, FailbenchEnv, Simulation, make_failbench_env
from plugins.envs.experts import Expert
from plugins.envs.randomization import RandomizationSample
from plugins.envs.tasks import TaskSpec, task_spec

#: gym-aloha's reward when a task is done.
SUCCESS_REWARD = 4
#: The finger geoms of each arm, as gym-aloha names them.
FINGERS = {side: (f"vx300s_{side}/10_left_gripper_finger", f"vx300s_{side}/10_right_gripper_finger")
           for side in ("left", "right")}


class NoCameras:
    """Mixin for gym-aloha's task classes: an empty observation instead of three camera renders per step.

    The adapter and the expert read what they need from the physics themselves.
    """

    def get_observation(self, physics: Any) -> OrderedDict:
        return OrderedDict()


class _Placed(NoCameras):
    """Mixin for gym-aloha's joint-space task classes: episodes start with the objects at :attr:`layout`."""

    layout: np.ndarray

    def initialize_episode(self, physics: Any) -> None:
        aloha_tasks.BOX_POSE[0] = self.layout  # gym-aloha's tasks read the initial object poses from here
        super().initialize_episode(physics)  # type: ignore[misc]


class _TransferCube(_Placed, aloha_tasks.TransferCubeTask):
    pass


class _Insertion(_Placed, aloha_tasks.InsertionTask):
    pass


@dataclass(frozen=True)
class _Scene:
    """What differs between the two tasks: XML, task class, object bodies and their initial poses by seed."""

    xml: str
    task_class: type
    bodies: tuple[str, ...]
    spawn: Callable[[int], np.ndarray]


SCENES: dict[str, _Scene] = {
    "transfer_cube": _Scene("bimanual_viperx_transfer_cube.xml", _TransferCube, ("box",), sample_box_pose),
    "insertion": _Scene("bimanual_viperx_insertion.xml", _Insertion, ("peg", "socket"),
                        lambda seed: np.concatenate(sample_insertion_pose(seed))),
}
#: The model fields a reset restores before applying the episode's randomisation (and grip force scale).
_RANDOMIZED = ("body_mass", "body_inertia", "geom_friction", "dof_damping", "cam_pos", "actuator_gainprm",
               "actuator_biasprm")
#: The ``env_state`` name of each object body (its first part: ``cube_pos``, ``peg_pos``, ...).
_STATE_NAMES = {"box": "cube", "peg": "peg", "socket": "socket"}


class AlohaPlugin(EnvPlugin):
    """Builds ``aloha:<task>`` environments: ``obs_mode`` ``state`` or ``rgb``, ``image_size=(h, w)``."""

    def make(self, task: str, *, seed: int, **options: Any) -> FailbenchEnv:
        return make_failbench_env(AlohaSimulation, task_spec("aloha", task), seed=seed, **options)


class AlohaSimulation(Simulation):
    """One gym-aloha scene in MuJoCo, stepped under 14-d joint-position actions."""

    def __init__(self, task: TaskSpec, *, control: Control, rgb: bool,
                 image_size: tuple[int, int] = IMAGE_SIZE) -> None:
        self.task, self.control, self.rgb = task, control, rgb
        height, width = (int(v) for v in image_size)
        self.image_shape = (height, width, 3)
        self._scene = SCENES[task.family]
        self.physics = mujoco.Physics.from_xml_path(str(constants.ASSETS_DIR / self._scene.xml))
        self._task = self._scene.task_class()
        self.env = ControlEnvironment(self.physics, self._task, time_limit=float("inf"),
                                      control_timestep=constants.DT, flat_observation=False)
        model = self.physics.model
        self._bodies = [model.name2id(name, "body") for name in self._scene.bodies]
        self._geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in self._bodies]
        self._nominal = {name: getattr(model, name).copy() for name in _RANDOMIZED}
        self._fingers = {side: [model.name2id(name, "geom") for name in names] for side, names in FINGERS.items()}
        self._finger_actuators = [a for a in range(model.nu) if model.actuator_trntype[a] == 0
                                  and model.id2name(model.actuator_trnid[a, 0], "joint").endswith("finger")]
        self._camera = model.name2id(CAMERA, "camera")
        self._reward = 0.0

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int, randomization: RandomizationSample) -> None:
        layout = np.array(self._scene.spawn(int(seed) % 2**32), dtype=np.float64)
        for index in range(len(self._bodies)):
            layout[7 * index:7 * index + 2] += randomization.layout_shift
        self._task.layout = layout
        self._randomize(randomization)
        self.env.reset()
        self._reward = float(self._task.get_reward(self.physics))

    def _randomize(self, randomization: RandomizationSample) -> None:
        model = self.physics.model
        for name in _RANDOMIZED:
            getattr(model, name)[:] = self._nominal[name]
        model.body_mass[self._bodies] *= randomization.mass_scale
        model.body_inertia[self._bodies] *= randomization.mass_scale
        model.geom_friction[self._geoms, 0] *= randomization.friction_scale
        if randomization.damping is not None:
            # failbench's damping is a rate (1/s); MuJoCo's is a force per velocity, so scale by mass and inertia
            for body in self._bodies:
                start = model.body_dofadr[body]
                rates = np.concatenate([np.full(3, model.body_mass[body]), model.body_inertia[body]])
                model.dof_damping[start:start + 6] = randomization.damping * rates
        model.cam_pos[self._camera] += randomization.camera_shift

    def step(self, action: np.ndarray) -> None:
        timestep = self.env.step(joint_command(action))
        self._reward = float(timestep.reward)

    # -- state ----------------------------------------------------------------------------------
    def robot_state(self) -> dict[str, np.ndarray]:
        return {"qpos": aloha_tasks.BimanualViperXTask.get_qpos(self.physics)}

    def task_state(self) -> dict[str, np.ndarray]:
        data = self.physics.data
        state: dict[str, np.ndarray] = {}
        for name, body in zip(self._scene.bodies, self._bodies):
            state[f"{_STATE_NAMES[name]}_pos"] = data.xpos[body].copy()
            state[f"{_STATE_NAMES[name]}_quat"] = data.xquat[body].copy()
        return state

    def success(self) -> bool:
        return self._reward == SUCCESS_REWARD

    def is_grasping(self) -> bool:
        """Whether both fingers of one gripper touch the main object (the cube; the peg)."""
        data, model = self.physics.data, self.physics.model
        main = self._bodies[0]
        touching: set[int] = set()
        for contact in data.contact[:data.ncon]:
            bodies = (model.geom_bodyid[contact.geom1], model.geom_bodyid[contact.geom2])
            if main in bodies:
                touching.update((contact.geom1, contact.geom2))
        return any(all(finger in touching for finger in fingers) for fingers in self._fingers.values())

    def displace_object(self, delta: np.ndarray) -> None:
        model, data = self.physics.model, self.physics.data
        joint = model.body_jntadr[self._bodies[0]]
        start = model.jnt_qposadr[joint]
        data.qpos[start:start + 3] += np.asarray(delta, dtype=np.float64)
        data.qvel[model.jnt_dofadr[joint]:model.jnt_dofadr[joint] + 6] = 0.0
        self.physics.forward()

    def set_grip_force_scale(self, scale: float) -> None:
        model, nominal = self.physics.model, self._nominal
        for actuator in self._finger_actuators:
            model.actuator_gainprm[actuator, 0] = nominal["actuator_gainprm"][actuator, 0] * scale
            model.actuator_biasprm[actuator, 1] = nominal["actuator_biasprm"][actuator, 1] * scale

    def hold_action(self, action: np.ndarray) -> np.ndarray:
        held = normalized_action(self.robot_state()["qpos"])
        grippers = list(GRIPPER_DIMS)
        held[grippers] = action[grippers]
        return held

    def render(self) -> np.ndarray:
        height, width, _ = self.image_shape
        return self.physics.render(height=height, width=width, camera_id=self._camera)

    def make_expert(self) -> Expert:
        from plugins.envs.aloha_expert import AlohaExpert

        return AlohaExpert(self.task.family)

    def close(self) -> None:
        if self.physics is not None:
            self.physics.free()
            self.physics = None
