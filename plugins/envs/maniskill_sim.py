"""ManiSkill3 tasks behind the failbench convention: CPU physics, SAPIEN's CPU renderer, offline assets.

Each env wraps one ManiSkill env made with ``sim_backend="cpu"``,
``render_backend="sapien_cpu"``, ``reward_mode="none"`` and the
``pd_ee_delta_pos`` / ``pd_ee_delta_pose`` controller. ManiSkill's own
observation is not used (``obs_mode="none"``, or ``"rgb"`` for camera images):
the convention's ``state`` and ``env_state`` are read from the scene, and
success is ManiSkill's ``evaluate()``. The camera is each task's default
128×128 ``base_camera``. ``MS_SKIP_ASSET_DOWNLOAD_PROMPT=1`` is set, so a task
whose assets are missing fails at once instead of asking to download.

SAPIEN needs a Vulkan device even for state observations; on a machine
without a GPU that is Mesa's lavapipe (see :data:`VULKAN_HINT`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from harness.contracts import EnvPlugin
from plugins.envs.convention import Control, FailbenchEnv, Simulation, make_failbench_env
from plugins.envs.geometry import quat_conjugate, quat_multiply, quat_rotate
from plugins.envs.randomization import RandomizationSample
from plugins.envs.tasks import TaskSpec, task_spec

VULKAN_HINT = ("SAPIEN (ManiSkill3) needs a Vulkan device even for state observations. Without a GPU install "
               "Mesa >= 25 lavapipe: `apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1` "
               "(scripts/setup.sh does it).")

#: Per family: the ManiSkill attribute of each pose in ``env_state``; the first one is the main object.
_POSES: dict[str, dict[str, str]] = {
    "pick": {"cube": "cube", "goal": "goal_site"},
    "push": {"cube": "obj", "goal": "goal_region"},
    "pull": {"cube": "obj", "goal": "goal_region"},
    "stack": {"cubeA": "cubeA", "cubeB": "cubeB"},
    "peg_insert": {"peg": "peg", "hole": "box"},
    "lift_peg": {"peg": "peg"},
}


class ManiSkillPlugin(EnvPlugin):
    """Builds ``maniskill:<Task-v1>`` environments (see :mod:`plugins.envs.convention` for options)."""

    def make(self, task: str, *, seed: int, **options: Any) -> FailbenchEnv:
        return make_failbench_env(ManiSkillSimulation, task_spec("maniskill", task), seed=seed, **options)


class ManiSkillSimulation(Simulation):
    """One ManiSkill3 env on the CPU."""

    def __init__(self, task: TaskSpec, *, control: Control, rgb: bool) -> None:
        self.task, self.control, self.rgb = task, control, rgb
        os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
        import gymnasium as gym
        import mani_skill.envs  # noqa: F401  (registers the tasks)
        import torch

        torch.set_num_threads(1)
        self._torch = torch
        try:
            env = gym.make(task.name, obs_mode="rgb" if rgb else "none", reward_mode="none",
                           control_mode=f"pd_{control}", sim_backend="cpu", render_backend="sapien_cpu")
        except RuntimeError as error:
            if "vulkan" in str(error).lower() or "device" in str(error).lower():
                raise RuntimeError(f"{task.env_id}: {VULKAN_HINT} ({error})") from error
            raise
        self._wrapped = env
        self.env = env.unwrapped
        self._poses = _POSES[task.family]
        self._main = next(iter(self._poses))
        self._success = False
        self._image: np.ndarray | None = None
        self._nominal: dict[tuple[str, int], Any] = {}

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int, randomization: RandomizationSample) -> None:
        self.env.reset(seed=seed)
        self._apply(randomization)
        self.set_grip_force_scale(1.0)
        self._success = bool(self.env.evaluate()["success"][0])
        if self.rgb:
            self._keep_image(self.env.get_obs())  # after the randomisation moved objects and camera

    def step(self, action: np.ndarray) -> None:
        command = np.array(action, dtype=np.float32)
        if self.control == "ee_delta_pose":
            command[3:6] = -command[3:6]  # ManiSkill scales rotations by rot_lower = -0.1, flipping their sign
        obs, _, _, _, info = self.env.step(command[None])
        self._success = bool(info["success"][0])
        self._keep_image(obs)

    def _keep_image(self, obs: Any) -> None:
        if self.rgb:
            self._image = obs["sensor_data"]["base_camera"]["rgb"][0].cpu().numpy().astype(np.uint8)

    # -- state ----------------------------------------------------------------------------------
    def robot_state(self) -> dict[str, np.ndarray]:
        robot = self.env.agent.robot
        tcp_pos, tcp_quat = self._in_base(self.env.agent.tcp.pose)
        return {"qpos": robot.get_qpos()[0].numpy(), "qvel": robot.get_qvel()[0].numpy(),
                "tcp_pos": tcp_pos, "tcp_quat": tcp_quat}

    def task_state(self) -> dict[str, np.ndarray]:
        state: dict[str, np.ndarray] = {}
        for name, attribute in self._poses.items():
            pose = self.env.box_hole_pose if name == "hole" else getattr(self.env, attribute).pose
            state[f"{name}_pos"], state[f"{name}_quat"] = self._in_base(pose)
        if self.task.family == "peg_insert":
            state["peg_half_size"] = self.env.peg_half_sizes[0].numpy()
            state["hole_radius"] = self.env.box_hole_radii[:1].numpy()
        return state

    def _in_base(self, pose: Any) -> tuple[np.ndarray, np.ndarray]:
        base = self.env.agent.robot.pose.raw_pose[0].numpy().astype(np.float64)
        raw = pose.raw_pose[0].numpy().astype(np.float64)
        inverse = quat_conjugate(base[3:])
        return quat_rotate(inverse, raw[:3] - base[:3]), quat_multiply(inverse, raw[3:])

    def success(self) -> bool:
        return self._success

    def is_grasping(self) -> bool:
        return bool(self.env.agent.is_grasping(getattr(self.env, self._poses[self._main]))[0])

    # -- perturbations --------------------------------------------------------------------------
    def displace_object(self, delta: np.ndarray) -> None:
        self._shift(getattr(self.env, self._poses[self._main]), delta)
        self._success = bool(self.env.evaluate()["success"][0])

    def _shift(self, actor: Any, delta: np.ndarray) -> None:
        from mani_skill.utils.structs.pose import Pose

        torch = self._torch
        raw = actor.pose.raw_pose.clone()
        raw[:, :3] += torch.as_tensor(np.asarray(delta), dtype=raw.dtype)
        actor.set_pose(Pose.create(raw))
        if actor.px_body_type == "dynamic":
            actor.set_linear_velocity(torch.zeros(1, 3))
            actor.set_angular_velocity(torch.zeros(1, 3))

    def set_grip_force_scale(self, scale: float) -> None:
        gripper = self.env.agent.controller.controllers["gripper"]
        config = gripper.config
        for joint in gripper.joints:
            joint.set_drive_properties(config.stiffness, config.damping, config.force_limit * scale)

    def _apply(self, randomization: RandomizationSample) -> None:
        from sapien import physx

        if np.any(randomization.layout_shift):
            for attribute in self._poses.values():
                self._shift(getattr(self.env, attribute), np.array([*randomization.layout_shift, 0.0]))
        for name, attribute in self._poses.items():
            for body in getattr(self.env, attribute)._bodies:
                if not isinstance(body, physx.PhysxRigidDynamicComponent):
                    continue
                mass, damping = self._remember(("mass", name), body, lambda b: (b.mass, b.linear_damping))
                body.set_mass(mass * randomization.mass_scale)
                value = damping if randomization.damping is None else randomization.damping
                body.set_linear_damping(value)
                body.set_angular_damping(value)
                for index, shape in enumerate(body.collision_shapes):
                    static, dynamic, restitution = self._remember(
                        (f"material{index}", name), shape, lambda s: _material_values(s.physical_material))
                    scale = randomization.friction_scale
                    shape.set_physical_material(physx.PhysxMaterial(static * scale, dynamic * scale, restitution))
        if self.rgb:
            import sapien

            camera = self.env._sensors["base_camera"].camera
            p, q = self._remember(("camera", "base"), camera, lambda c: (c.get_local_pose().p[0].numpy(),
                                                                         c.get_local_pose().q[0].numpy()))
            camera.set_local_pose(sapien.Pose(p=(p + randomization.camera_shift).astype(np.float32), q=q))

    def _remember(self, key: tuple[str, str], owner: Any, read: Callable[[Any], Any]) -> Any:
        """Nominal values of ``owner``, read before the first change (scenes rebuilt on reset are read anew)."""
        cached = self._nominal.get(key)
        if cached is None or cached[0] is not owner:
            cached = (owner, read(owner))
            self._nominal[key] = cached
        return cached[1]

    def render(self) -> np.ndarray:
        if self._image is None:
            raise RuntimeError(f"{self.task.env_id}: images need obs_mode='rgb'")
        return self._image

    def close(self) -> None:
        self._wrapped.close()


def _material_values(material: Any) -> tuple[float, float, float]:
    return material.static_friction, material.dynamic_friction, material.restitution
