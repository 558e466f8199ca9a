"""The one observation and action convention of failbench environments, shared by every simulator.

What follows is the convention of the Panda tasks (ManiSkill and PyBullet).
The ALOHA tasks (:mod:`plugins.envs.aloha_sim`) run on a second *embodiment*
(:data:`plugins.envs.tasks.EMBODIMENTS`): the same observation keys, labels
and injections, but their own ``state`` layout, frame, camera and 14-d
joint-position actions, described in :mod:`plugins.envs.aloha_convention`.

**Frames and units.** Every position and orientation is expressed in the robot
base frame (x forward, y left, z up, origin at the base of the Panda), in
metres and unit quaternions ``(w, x, y, z)``, signed to lie in the hemisphere of
the identity (objects) or of the downward-pointing gripper ``(0, 1, 0, 0)`` (the TCP),
so that they change continuously in normal use. The table top is
at z = 0 in the base frame; objects spawn around (0.615, 0) in front of the
robot. Control runs at 20 Hz: one ``step`` is 50 ms of simulated time.

**Observation** (a dict, float32):

- ``state``: proprioception, laid out as :data:`plugins.envs.tasks.STATE_LAYOUT`:
  joint positions (9: seven arm angles in rad, two finger positions in m),
  joint velocities (9), the tool centre point (TCP) position (3) and orientation (4).
- ``env_state``: the task's object and goal poses, laid out as its family's
  ``env_state`` (:data:`plugins.envs.tasks.FAMILIES`), e.g. ``cube_pos, cube_quat, goal_pos``.
- ``rgb`` (only with ``obs_mode="rgb"``): a 128×128×3 uint8 image from a fixed camera
  looking at the workspace from in front of the robot.

**Action** (float32 in [-1, 1]):

- ``control="ee_delta_pos"`` (default for tasks without rotation): ``[dx, dy, dz, gripper]``;
- ``control="ee_delta_pose"``: ``[dx, dy, dz, rx, ry, rz, gripper]``.

``d*`` moves the TCP target by up to :data:`POS_SCALE` m per step along the base
axes (relative to the current TCP pose); ``r*`` is a rotation vector in the base
frame, up to :data:`ROT_SCALE` rad per step, applied about the TCP. ``gripper``
sets the finger target linearly, -1 = closed, +1 = open (0.04 m per finger).
ManiSkill realises this with its ``pd_ee_delta_pos`` / ``pd_ee_delta_pose``
controllers, PyBullet with damped IK to the same target; in both the PD tracking
reaches only part of a full-scale target within one step.

``info["success"]`` is the simulator's own success test, on every step (reset
included). ``info["failure_mode"]`` and ``info["failure_onset"]`` are the
ground-truth labels of injected failures (``"none"`` and ``None`` until one is
applied); ``info["injections"]`` details each configured mode.
"""

from __future__ import annotations

import abc
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from plugins.envs.experts import Expert, make_expert
from plugins.envs.geometry import POINTING_DOWN, canonical_quat
from plugins.envs.injection import InjectionLike, Injector, parse_injections
from plugins.envs.randomization import Randomization, RandomizationLike, RandomizationSample
from plugins.envs.tasks import FAMILIES, TaskSpec, split_observation

#: Metres of TCP target offset per unit of a position action.
POS_SCALE = 0.1
#: Radians of TCP target rotation per unit of a rotation action.
ROT_SCALE = 0.1
CONTROL_FREQ = 20
IMAGE_SIZE = 128
Control = Literal["ee_delta_pos", "ee_delta_pose", "joint_pos"]
ObsMode = Literal["state", "rgb"]
_OBS_MODES = ("state", "rgb")


class Simulation(abc.ABC):
    """One simulator's scene for one task. :class:`FailbenchEnv` adds the convention, injections and limits.

    Poses are returned in the robot base frame (see the module docstring);
    ``step`` receives a clipped convention action of the size the task's
    embodiment gives its control mode (4 or 7 for the Panda).
    """

    task: TaskSpec
    control: Control
    #: The shape of :meth:`render`'s image.
    image_shape: tuple[int, int, int] = (IMAGE_SIZE, IMAGE_SIZE, 3)

    @abc.abstractmethod
    def reset(self, seed: int, randomization: RandomizationSample) -> None:
        """Start a new episode from ``seed``, with the sampled domain randomisation applied."""

    @abc.abstractmethod
    def step(self, action: np.ndarray) -> None:
        """Advance one 50 ms control step under the convention action."""

    @abc.abstractmethod
    def robot_state(self) -> dict[str, np.ndarray]:
        """The entries of the embodiment's ``state`` layout, by name (Panda: ``qpos``, ``qvel``, ``tcp_pos``,
        ``tcp_quat`` in the base frame)."""

    @abc.abstractmethod
    def task_state(self) -> dict[str, np.ndarray]:
        """The entries of the family's ``env_state`` layout, by name (base frame)."""

    @abc.abstractmethod
    def success(self) -> bool:
        """The task's own success test for the current state."""

    @abc.abstractmethod
    def is_grasping(self) -> bool:
        """Whether the gripper holds the task's main object (the cube, cube A or the peg)."""

    @abc.abstractmethod
    def displace_object(self, delta: np.ndarray) -> None:
        """Teleport the main object by ``delta`` (m, base frame) and stop it."""

    @abc.abstractmethod
    def set_grip_force_scale(self, scale: float) -> None:
        """Scale the finger drive force (1 = nominal); a small scale lets a held object slip."""

    @abc.abstractmethod
    def render(self) -> np.ndarray:
        """The camera image, :attr:`image_shape` uint8."""

    def hold_action(self, action: np.ndarray) -> np.ndarray:
        """``action`` with its motion commands replaced by ones that keep the robot where it is (grippers kept).

        Under delta control (the Panda's) that is a zero motion command.
        """
        held = np.zeros_like(action)
        grippers = list(self.task.embodiment.gripper_dims)
        held[grippers] = action[grippers]
        return held

    def make_expert(self) -> Expert:
        """A new scripted expert for this task (the family's waypoint expert of :mod:`plugins.envs.experts`)."""
        return make_expert(self.task.family, self.control)

    def close(self) -> None:
        """Release the simulator."""


class FailbenchEnv(gym.Env):
    """A ``gymnasium.Env`` following the failbench convention around one :class:`Simulation`.

    Reset seeds derive the simulator's, the randomisation's and each
    injection's random streams from one episode seed, so the same task, seed
    and injection give an identical trajectory. Episodes end when the task
    succeeds (``terminate_on_success``) or after ``max_steps`` steps.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(self, sim: Simulation, *, seed: int, max_steps: int | None = None, obs_mode: ObsMode = "state",
                 inject: InjectionLike = None, randomize: RandomizationLike = None,
                 terminate_on_success: bool = True) -> None:
        self.sim = sim
        self.task = sim.task
        self.control = sim.control
        self.max_steps = int(max_steps or self.task.max_steps)
        self.obs_mode = obs_mode
        self.terminate_on_success = terminate_on_success
        self.randomization = Randomization.coerce(randomize)
        self.injector = self._make_injector(inject)
        self.render_mode = "rgb_array"
        embodiment = self.task.embodiment
        self.metadata = {**self.metadata, "render_fps": embodiment.control_freq}
        self.state_layout = embodiment.state_layout
        self.env_state_layout = FAMILIES[self.task.family].env_state
        spaces: dict[str, gym.Space] = {
            "state": _box(sum(size for _, size in self.state_layout)),
            "env_state": _box(sum(size for _, size in self.env_state_layout)),
        }
        if obs_mode == "rgb":
            spaces["rgb"] = gym.spaces.Box(0, 255, sim.image_shape, np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (embodiment.action_size(self.control),), np.float32)
        self._seed = int(seed)
        self._t = 0
        self.reset(seed=self._seed)

    # -- gymnasium ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; without ``seed`` the next episode seed follows the previous one.

        ``options`` may set ``inject`` and ``randomize`` for this episode
        (instead of those the env was made with); the seed and these two
        define the episode completely.
        """
        options = dict(options or {})
        unknown = sorted(set(options) - {"inject", "randomize"})
        if unknown:
            raise ValueError(f"{self.task.env_id}: unknown reset option(s) {unknown}; use 'inject' and 'randomize'")
        if seed is None:
            seed = self._seed + 1
        super().reset(seed=seed)
        self._seed = int(seed)
        self._episode_injector = (self._make_injector(options["inject"]) if "inject" in options
                                  else self.injector)
        randomization = (Randomization.coerce(options["randomize"]) if "randomize" in options
                         else self.randomization)
        sim_seq, randomization_seq, injection_seq = np.random.SeedSequence(self._seed).spawn(3)
        sample = randomization.sample(np.random.default_rng(randomization_seq))
        self.sim.reset(int(sim_seq.generate_state(1)[0]), sample)
        self._episode_injector.reset(injection_seq, self.max_steps)
        self._t = 0
        obs = self._episode_injector.corrupt_observation(0, self._observe())
        return obs, self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if action.shape != self.action_space.shape:
            raise ValueError(f"{self.task.env_id} ({self.control}) takes actions of shape "
                             f"{self.action_space.shape}, got {action.shape}")
        action = np.clip(action, -1.0, 1.0)
        action = self._episode_injector.alter_action(self._t, action, self.sim)
        self.sim.step(action)
        self._t += 1
        obs = self._episode_injector.corrupt_observation(self._t, self._observe())
        info = self._info()
        terminated = bool(info["success"] and self.terminate_on_success)
        truncated = self._t >= self.max_steps
        return obs, float(info["success"]), terminated, truncated, info

    def render(self) -> np.ndarray:
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()

    # -- failbench ----------------------------------------------------------------------------
    def _make_injector(self, inject: InjectionLike) -> Injector:
        return Injector(parse_injections(inject), rendering=self.obs_mode == "rgb", where=self.task.env_id,
                        grippers=self.task.embodiment.gripper_dims)

    def make_expert(self) -> Expert:
        """A new scripted expert for this task, acting on this env's observations (privileged ``env_state``)."""
        return self.sim.make_expert()

    @property
    def elapsed_steps(self) -> int:
        return self._t

    def split_observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The named parts of ``obs["state"]`` and ``obs["env_state"]`` (e.g. ``tcp_pos``, ``cube_pos``)."""
        return split_observation(obs, self.task.family)

    def _observe(self) -> dict[str, np.ndarray]:
        robot, task = self.sim.robot_state(), self.sim.task_state()
        if "tcp_quat" in robot:
            robot["tcp_quat"] = canonical_quat(robot["tcp_quat"], POINTING_DOWN)
        task = {name: canonical_quat(value) if name.endswith("_quat") else value for name, value in task.items()}
        obs = {"state": _join(robot, self.state_layout), "env_state": _join(task, self.env_state_layout)}
        if self.obs_mode == "rgb":
            obs["rgb"] = self.sim.render()
        return obs

    def _info(self) -> dict[str, Any]:
        return {"success": bool(self.sim.success()), "elapsed_steps": self._t, **self._episode_injector.labels()}


def make_failbench_env(sim_class: type[Simulation], task: TaskSpec, *, seed: int, control: Control | None = None,
                       obs_mode: ObsMode = "state", max_steps: int | None = None, inject: InjectionLike = None,
                       randomize: RandomizationLike = None, terminate_on_success: bool = True,
                       **sim_options: Any) -> FailbenchEnv:
    """Build ``sim_class`` for ``task`` and wrap it; shared by every simulator's :class:`EnvPlugin`."""
    controls = tuple(name for name, _ in task.embodiment.controls)
    control = control or ("ee_delta_pose" if FAMILIES[task.family].rotation else controls[0])
    if control not in controls:
        raise ValueError(f"{task.env_id}: unknown control {control!r}; use one of {controls}")
    if obs_mode not in _OBS_MODES:
        raise ValueError(f"{task.env_id}: unknown obs_mode {obs_mode!r}; use one of {_OBS_MODES}")
    if FAMILIES[task.family].rotation and control == "ee_delta_pos":
        raise ValueError(f"{task.env_id} needs rotation control: use control='ee_delta_pose'")
    sim = sim_class(task, control=control, rgb=obs_mode == "rgb", **sim_options)
    return FailbenchEnv(sim, seed=seed, max_steps=max_steps, obs_mode=obs_mode, inject=inject,
                        randomize=randomize, terminate_on_success=terminate_on_success)


def _box(size: int) -> gym.spaces.Box:
    return gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)


def _join(values: dict[str, np.ndarray], layout: tuple[tuple[str, int], ...]) -> np.ndarray:
    return np.concatenate([np.asarray(values[name], dtype=np.float32).reshape(size) for name, size in layout])
