"""Meta-World tasks (``metaworld:<task>``, 50 of them): Meta-World v3's Sawyer scenes behind failbench.

Each env builds Meta-World's own task class (``metaworld.env_dict.ALL_V3_ENVIRONMENTS``)
with its goal observable, and draws each episode's object and goal positions
from the episode's simulator seed (Meta-World's ``_random_reset_space``),
(Meta-World's own generator, seeded, with its own rules on which layouts are
valid) instead of Meta-World's 50 frozen goals per task: the same seed gives
the same episode, and every seed a new one.

**Observation.** ``state`` is Meta-World's proprioception (:data:`plugins.envs.tasks.SAWYER_STATE_LAYOUT`:
hand position, finger opening); ``env_state`` its two object slots (position
and quaternion, zeros where a task has one object), the goal position and the
task's one-hot over the 50 tasks (:data:`plugins.envs.tasks.METAWORLD_ENV_STATE`).
Positions are in Meta-World's world frame (m). Meta-World's observation also
stacks the previous step's 18 values; failbench leaves them out (a policy that
wants history keeps it, as :class:`MetaWorldExpert` does). ``rgb`` renders the
``corner`` camera through MuJoCo (``MUJOCO_GL`` defaults to ``egl``).

**Action** (4-d, in [-1, 1], 80 Hz: one step is Meta-World's 5 physics steps of
2.5 ms): ``[dx, dy, dz, gripper]``; ``d*`` moves the hand's mocap target by up to
1 cm per step (Meta-World's ``action_scale``), ``gripper`` follows failbench's
sign, −1 closed and +1 open (Meta-World's own is the opposite; the adapter flips it).

**Success** is Meta-World's ``info["success"]`` of the last step. The episode
limit is Meta-World's 500 steps; Meta-World's own time limit is lifted so that
failbench's ``max_steps`` rules. A step on which MuJoCo meets non-finite
accelerations (and resets the state, which Meta-World would not notice) raises
:class:`SimulationInstabilityError`, so the collector marks that episode (and
only it) errored.

**Main object.** Meta-World's own ``_get_id_main_object`` fails on 33 of the 50
tasks with MuJoCo 3.8 (it calls removed MuJoCo functions or names a geom the
scene lacks), so the adapter finds the main object itself: the body of the geom nearest to
the first object position of the observation at reset, and the top-level body
it hangs from. Grasping is both finger pads touching that body's subtree;
``knock`` teleports it where it moves freely (a free joint) and raises a
clear error on tasks whose object is hinged or on a rail (doors, drawers,
buttons). Domain randomisation scales the main object's mass, inertia and
friction, sets its joints' damping, shifts the first position Meta-World
draws at reset (the main object's in most tasks) and moves the camera.
"""

from __future__ import annotations

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: headless rendering through Mesa's EGL

from typing import Any

import mujoco
import numpy as np
from metaworld.env_dict import ALL_V3_ENVIRONMENTS
from metaworld.policies import ENV_POLICY_MAP

from harness.contracts import EnvPlugin
from plugins.envs.convention import Control, FailbenchEnv, Simulation, make_failbench_env
from plugins.envs.experts import Expert
from plugins.envs.metaworld_tasks import TASK_NAMES
from plugins.envs.randomization import RandomizationSample
from plugins.envs.tasks import TaskSpec, task_spec

CAMERA = "corner"
IMAGE_SIZE = (128, 128)
#: The length of Meta-World's per-step observation block (hand 3, gripper 1, two object poses 14).
_FRAME = 18
_PADS = ("leftpad_geom", "rightpad_geom")
_RANDOMIZED = ("body_mass", "body_inertia", "geom_friction", "dof_damping", "cam_pos", "actuator_gainprm",
               "actuator_biasprm")
_FREE_JOINT = 0
# Meta-World's scripted policies warn on every step whose command they clip (they mean to: their gains are high).
warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high", category=UserWarning)
#: MuJoCo's warning for non-finite accelerations, after which it resets the simulation state by itself.
_BAD_ACCELERATION = int(mujoco.mjtWarning.mjWARN_BADQACC)
#: The top-level bodies of every Meta-World scene that are not task objects: the Sawyer, its mocap target, the
#: table and the wall behind it.
_SCENERY_ROOTS = frozenset({"base", "mocap", "tablelink", "RetainingWall"})


class SimulationInstabilityError(RuntimeError):
    """Meta-World reported a MuJoCo instability; the episode cannot go on."""


class MetaWorldPlugin(EnvPlugin):
    """Builds ``metaworld:<task>`` environments: ``obs_mode`` ``state`` or ``rgb``, ``image_size=(h, w)``."""

    def make(self, task: str, *, seed: int, **options: Any) -> FailbenchEnv:
        return make_failbench_env(MetaWorldSimulation, task_spec("metaworld", task), seed=seed, **options)


class MetaWorldSimulation(Simulation):
    """One Meta-World v3 task in MuJoCo, stepped under failbench's 4-d end-effector delta actions."""

    def __init__(self, task: TaskSpec, *, control: Control, rgb: bool,
                 image_size: tuple[int, int] = IMAGE_SIZE) -> None:
        self.task, self.control, self.rgb = task, control, rgb
        height, width = (int(v) for v in image_size)
        self.image_shape = (height, width, 3)
        self.env = ALL_V3_ENVIRONMENTS[task.name](render_mode="rgb_array" if rgb else None, camera_name=CAMERA,
                                                  width=width, height=height)
        self.env._set_task_called = True  # no Meta-World Task: each reset draws a new layout from the seed
        self.env._freeze_rand_vec, self.env.seeded_rand_vec = False, True
        self._layout_shift = np.zeros(2)
        self.env._get_state_rand_vec = self._shifted_layout  # Meta-World resamples layouts that break its rules
        self.env._partially_observable = False
        self.env.__dict__.pop("sawyer_observation_space", None)  # a cached property that depends on the flag
        self.env.max_path_length = np.iinfo(np.int64).max  # failbench's max_steps ends episodes
        model = self.env.model
        self._nominal = {name: getattr(model, name).copy() for name in _RANDOMIZED}
        self._pads = [model.geom(name).id for name in _PADS]
        self._camera = model.camera(CAMERA).id
        self._onehot = np.zeros(len(TASK_NAMES))
        self._onehot[TASK_NAMES.index(task.name)] = 1.0
        self._obs = np.zeros(39)
        self._success = False
        self._bad_accelerations = 0
        self._main_body = self._main_root = -1
        self._main_geoms: set[int] = set()

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int, randomization: RandomizationSample) -> None:
        env = self.env
        self._layout_shift = np.asarray(randomization.layout_shift, dtype=np.float64)
        env.seed(int(seed) % 2**32)  # Meta-World draws the layout from its own generator (seeded_rand_vec)
        self._restore_model()
        env.reset()
        # Some tasks set joint positions in reset without recomputing the kinematics, so Meta-World's reset
        # observation (and a success test on it) can show stale poses (window-close starts "closed"): recompute.
        mujoco.mj_forward(env.model, env.data)
        self._obs = env._get_obs()
        self._find_main_object()
        self._randomize(randomization)
        self._bad_accelerations = self.env.data.warning[_BAD_ACCELERATION].number
        self._success = bool(env.evaluate_state(self._obs, np.zeros(4))[1]["success"])

    def _shifted_layout(self) -> np.ndarray:
        """Meta-World's layout draw with the episode's ``object_shift`` added to its first position's x and y."""
        layout = type(self.env)._get_state_rand_vec(self.env).copy()
        layout[:2] += self._layout_shift
        return layout

    def _restore_model(self) -> None:
        model = self.env.model
        for name in _RANDOMIZED:
            getattr(model, name)[:] = self._nominal[name]

    def _find_main_object(self) -> None:
        """The body of the geom nearest to the observation's first object position, its top-level body and that
        subtree's geoms."""
        model, data = self.env.model, self.env.data
        position = self._obs[4:7]
        candidates = [geom for geom in range(model.ngeom) if model.geom_bodyid[geom] > 0 and
                      model.body(int(model.body_rootid[model.geom_bodyid[geom]])).name not in _SCENERY_ROOTS]
        nearest = min(candidates, key=lambda geom: float(np.linalg.norm(data.geom_xpos[geom] - position)))
        self._main_body = int(model.geom_bodyid[nearest])
        self._main_root = int(model.body_rootid[self._main_body])
        self._main_geoms = {geom for geom in range(model.ngeom)
                            if model.body_rootid[model.geom_bodyid[geom]] == self._main_root}

    def _randomize(self, randomization: RandomizationSample) -> None:
        model = self.env.model
        bodies = [body for body in range(model.nbody) if model.body_rootid[body] == self._main_root]
        model.body_mass[bodies] *= randomization.mass_scale
        model.body_inertia[bodies] *= randomization.mass_scale
        model.geom_friction[sorted(self._main_geoms), 0] *= randomization.friction_scale
        if randomization.damping is not None:
            for body in bodies:
                start, count = model.body_dofadr[body], model.body_dofnum[body]
                model.dof_damping[start:start + count] = randomization.damping * model.body_mass[body]
        model.cam_pos[self._camera] += randomization.camera_shift

    def step(self, action: np.ndarray) -> None:
        command = np.asarray(action, dtype=np.float64).copy()
        command[3] = -command[3]  # failbench: +1 open; Meta-World: +1 closes
        obs, _, _, _, info = self.env.step(command)
        data = self.env.data
        if data.warning[_BAD_ACCELERATION].number > self._bad_accelerations or not np.isfinite(data.qpos).all():
            raise SimulationInstabilityError(f"{self.task.env_id}: MuJoCo became unstable at step "
                                             f"{self.env.curr_path_length} (bad accelerations: MuJoCo reset the "
                                             f"simulation state)")
        self._obs, self._success = obs, bool(info["success"])

    # -- state ----------------------------------------------------------------------------------
    def robot_state(self) -> dict[str, np.ndarray]:
        return {"hand_pos": self._obs[0:3], "gripper": self._obs[3:4]}

    def task_state(self) -> dict[str, np.ndarray]:
        obs = self._obs
        return {"object_pos": obs[4:7], "object_quat": obs[7:11], "object2_pos": obs[11:14],
                "object2_quat": obs[14:18], "goal_pos": obs[36:39], "task_onehot": self._onehot}

    def success(self) -> bool:
        return self._success

    def is_grasping(self) -> bool:
        """Whether both finger pads touch the main object (its whole top-level body: a handle counts)."""
        data = self.env.data
        touched: set[int] = set()
        for contact in data.contact[:data.ncon]:
            pair = {int(contact.geom1), int(contact.geom2)}
            for pad in self._pads:
                if pad in pair and pair & self._main_geoms:
                    touched.add(pad)
        return len(touched) == len(self._pads)

    def displace_object(self, delta: np.ndarray) -> None:
        model, data = self.env.model, self.env.data
        body = self._main_body
        while model.body_jntnum[body] == 0 and model.body_parentid[body] != 0:
            body = model.body_parentid[body]
        joint = model.body_jntadr[body]
        if model.body_jntnum[body] == 0 or model.jnt_type[joint] != _FREE_JOINT:
            raise ValueError(f"{self.task.env_id}: the main object ({model.body(self._main_body).name!r}) does not "
                             f"move freely (it is hinged, on a rail or fixed), so it cannot be knocked; "
                             f"inject another mode on this task")
        start = model.jnt_qposadr[joint]
        data.qpos[start:start + 3] += np.asarray(delta, dtype=np.float64)
        data.qvel[model.jnt_dofadr[joint]:model.jnt_dofadr[joint] + 6] = 0.0
        mujoco.mj_forward(model, data)

    def set_grip_force_scale(self, scale: float) -> None:
        # The Sawyer's two actuators are the finger position servos, force = kp * (ctrl - q): scaling kp (in the
        # gain and the bias) scales the grip force.
        model = self.env.model
        model.actuator_gainprm[:, 0] = self._nominal["actuator_gainprm"][:, 0] * scale
        model.actuator_biasprm[:, 1] = self._nominal["actuator_biasprm"][:, 1] * scale

    def render(self) -> np.ndarray:
        if self.env.render_mode != "rgb_array":
            self.env.render_mode = "rgb_array"
        return np.ascontiguousarray(self.env.render(), dtype=np.uint8)

    def make_expert(self) -> Expert:
        return MetaWorldExpert(self.task.name)

    def close(self) -> None:
        self.env.close()


class MetaWorldExpert:
    """Meta-World's scripted policy for one task (``metaworld.policies``), acting on failbench observations.

    It rebuilds Meta-World's 39-value observation from ``state`` and ``env_state``
    (the previous step's values it keeps itself, as Meta-World stacks them, the
    first observation of an episode doubling as its own predecessor) and flips
    the gripper command to failbench's sign. Deterministic; corrupted
    observations (``obs_noise``, ``obs_delay``) reach it as they would reach a
    learned policy.
    """

    def __init__(self, task: str) -> None:
        if task not in ENV_POLICY_MAP:
            raise ValueError(f"no Meta-World expert for task {task!r}; tasks: {', '.join(sorted(ENV_POLICY_MAP))}")
        self.task = task
        self._policy = ENV_POLICY_MAP[task]()
        self._previous: np.ndarray | None = None

    def reset(self, seed: int) -> None:
        self._previous = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        env_state = np.asarray(obs["env_state"], dtype=np.float64)
        frame = np.concatenate([np.asarray(obs["state"], dtype=np.float64), env_state[:_FRAME - 4]])
        previous = frame if self._previous is None else self._previous
        self._previous = frame
        action = np.clip(self._policy.get_action(np.concatenate([frame, previous, env_state[_FRAME - 4:_FRAME - 1]])),
                         -1.0, 1.0).astype(np.float32)
        action[3] = -action[3]
        return action
