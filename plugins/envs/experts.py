"""Scripted experts: one waypoint controller per task family, shared by every simulator.

An expert acts on the convention's observation only (``state`` plus the
privileged ``env_state``), so the same code drives ManiSkill and PyBullet, and
corrupted observations (``obs_noise``, ``obs_delay``) reach it like they would
reach a learned policy. Get one with ``env.make_expert()``
(:meth:`plugins.envs.convention.FailbenchEnv.make_expert`)::

    env = harness.make_env("pybullet:pick_cube", seed=0)
    expert = env.make_expert()
    obs, info = env.reset(seed=0)
    expert.reset(seed=0)
    while True:
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break

An expert walks through :class:`Waypoint` s: a TCP position target (a function
of the current observation, so it follows moving objects), an optional
orientation target, a gripper command and a completion test. It is
deterministic; ``reset(seed)`` only restarts it (the seed is accepted so that
experts fit the policy interface).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from plugins.envs.geometry import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_multiply,
    quat_rotate,
    rotation_between,
)
from plugins.envs.tasks import split_observation

Parts = dict[str, np.ndarray]
OPEN, CLOSED = 1.0, -1.0
_POS_SCALE, _ROT_SCALE = 0.1, 0.1
_POS_GAIN, _ROT_GAIN = 1.5, 1.0


@runtime_checkable
class Expert(Protocol):
    """What an expert offers: the policy interface of :mod:`harness.collect`."""

    def reset(self, seed: int) -> None:
        """Start a new episode."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The action for ``obs`` (float32, in [-1, 1])."""


@dataclass(frozen=True)
class Waypoint:
    """One phase of a scripted motion.

    ``position(parts)`` is the TCP target in the base frame, approached with
    the proportional ``gain``; ``orientation`` an optional TCP quaternion
    target (w, x, y, z). The phase ends when the TCP
    is within ``tolerance`` m of the target (and, with ``angle_tolerance``, of
    the orientation) or ``done(parts)`` holds, and then ``settle`` more steps
    have passed, or after ``max_steps`` steps in any case. ``remember(parts)``
    runs when the phase ends; the values it returns are added to the parts that
    later phases see (e.g. the TCP orientation at the grasp).
    """

    name: str
    position: Callable[[Parts], np.ndarray]
    gripper: float
    tolerance: float = 0.01
    settle: int = 0
    orientation: Callable[[Parts], np.ndarray] | None = None
    angle_tolerance: float = 0.05
    done: Callable[[Parts], bool] | None = None
    max_steps: int = 40
    remember: Callable[[Parts], Parts] | None = None
    gain: float = _POS_GAIN


class WaypointExpert:
    """Follows a family's waypoints with a clipped proportional controller on the TCP pose."""

    def __init__(self, family: str, waypoints: tuple[Waypoint, ...], *, rotation: bool) -> None:
        self.family = family
        self.waypoints = waypoints
        self.rotation = rotation
        self.reset(0)

    def reset(self, seed: int) -> None:
        self._phase, self._steps, self._settled = 0, 0, 0
        self._memory: Parts = {}

    @property
    def phase(self) -> str:
        """The name of the current waypoint."""
        return self.waypoints[self._phase].name

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        observed = {name: np.asarray(value, dtype=np.float64) for name, value in
                    split_observation(obs, self.family).items()}
        while True:
            parts = {**observed, **self._memory}
            waypoint = self.waypoints[self._phase]
            action, reached = self._command(waypoint, parts)
            if self._phase == len(self.waypoints) - 1 or not self._advance(waypoint, reached, parts):
                break
        return action

    def _advance(self, waypoint: Waypoint, reached: bool, parts: Parts) -> bool:
        self._steps += 1
        if reached:
            self._settled += 1
        if self._settled > waypoint.settle or self._steps > waypoint.max_steps:
            if waypoint.remember is not None:
                self._memory.update(waypoint.remember(parts))
            self._phase, self._steps, self._settled = self._phase + 1, 0, 0
            return True
        return False

    def _command(self, waypoint: Waypoint, parts: Parts) -> tuple[np.ndarray, bool]:
        error = waypoint.position(parts) - parts["tcp_pos"]
        motion = np.clip(waypoint.gain * error / _POS_SCALE, -1.0, 1.0)
        reached = bool(np.linalg.norm(error) <= waypoint.tolerance)
        if self.rotation:
            turn = np.zeros(3)
            if waypoint.orientation is not None:
                turn = rotation_between(parts["tcp_quat"], waypoint.orientation(parts))
                reached = reached and bool(np.linalg.norm(turn) <= waypoint.angle_tolerance)
            rotation = _ROT_GAIN * turn / _ROT_SCALE
            norm = np.linalg.norm(rotation)
            motion = np.concatenate([motion, rotation / norm if norm > 1 else rotation])
        if waypoint.done is not None:
            reached = reached or bool(waypoint.done(parts))
        return np.append(motion, waypoint.gripper).astype(np.float32), reached


def make_expert(family: str, control: str) -> WaypointExpert:
    """A new expert for ``family`` under ``control`` (``ee_delta_pos`` or ``ee_delta_pose``)."""
    if family not in _PLANS:
        raise ValueError(f"no scripted expert for task family {family!r}; families: {', '.join(_PLANS)}")
    return WaypointExpert(family, _PLANS[family](), rotation=control == "ee_delta_pose")


# -- the plans ------------------------------------------------------------------------------------
def _offset(name: str, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> Callable[[Parts], np.ndarray]:
    delta = np.array([dx, dy, dz])
    return lambda parts: parts[name] + delta


def _pick_up(cube: str) -> tuple[Waypoint, ...]:
    return (
        Waypoint("above", _offset(f"{cube}_pos", dz=0.06), OPEN, tolerance=0.015),
        Waypoint("descend", _offset(f"{cube}_pos"), OPEN, tolerance=0.006),
        Waypoint("grasp", _offset(f"{cube}_pos"), CLOSED, tolerance=1.0, settle=3,
                 done=lambda parts: parts["qpos"][7] + parts["qpos"][8] < 0.041),
    )


def _pick_plan() -> tuple[Waypoint, ...]:
    def to_goal(parts: Parts) -> np.ndarray:
        return parts["goal_pos"] + parts["tcp_pos"] - parts["cube_pos"]

    return (*_pick_up("cube"), Waypoint("to_goal", to_goal, CLOSED, tolerance=0.0, max_steps=10**6))


def _stack_plan() -> tuple[Waypoint, ...]:
    def carry(dz: float) -> Callable[[Parts], np.ndarray]:
        return lambda parts: parts["cubeB_pos"] + np.array([0.0, 0.0, dz]) + parts["tcp_pos"] - parts["cubeA_pos"]

    return (
        *_pick_up("cubeA"),
        Waypoint("lift", carry(0.08), CLOSED, tolerance=0.02),
        Waypoint("place", carry(0.042), CLOSED, tolerance=0.005, settle=1),
        Waypoint("release", carry(0.042), OPEN, tolerance=1.0, settle=2),
        Waypoint("retreat", _offset("cubeB_pos", dz=0.15), OPEN, tolerance=0.0, max_steps=10**6),
    )


def _slide_plan(direction: float) -> Callable[[], tuple[Waypoint, ...]]:
    """Push (direction +1, along +x) or pull (-1) the cube into the goal disc with a closed gripper."""
    behind = -0.05 * direction

    def plan() -> tuple[Waypoint, ...]:
        return (
            Waypoint("above", _offset("cube_pos", dx=behind, dz=0.06), CLOSED, tolerance=0.015),
            Waypoint("lower", _offset("cube_pos", dx=behind, dz=-0.005), CLOSED, tolerance=0.01),
            Waypoint("slide", lambda parts: np.array([parts["goal_pos"][0] + behind + 0.03 * direction,
                                                      parts["cube_pos"][1], parts["cube_pos"][2] - 0.005]),
                     CLOSED, tolerance=0.0, max_steps=10**6),
        )

    return plan


def _peg_axis(parts: Parts) -> np.ndarray:
    """The peg's long axis (its x axis, pointing to its head) in the base frame."""
    return quat_rotate(parts["peg_quat"], np.array([1.0, 0.0, 0.0]))


def _down_grasp(parts: Parts) -> np.ndarray:
    """The TCP pointing down with its closing (y) axis across the peg, of the two choices the nearer one."""
    axis = _peg_axis(parts)
    across = np.array([-axis[1], axis[0], 0.0]) / max(np.hypot(axis[0], axis[1]), 1e-9)
    down = np.array([0.0, 0.0, -1.0])
    candidates = [quat_from_matrix(np.column_stack([np.cross(y, down), y, down])) for y in (across, -across)]
    return min(candidates, key=lambda q: np.linalg.norm(rotation_between(parts["tcp_quat"], q)))


def _holding(parts: Parts) -> bool:
    return bool(parts["qpos"][7] + parts["qpos"][8] < 2 * parts.get("peg_half_size", np.full(3, 0.025))[2] + 0.002)


def _grasp_peg(grasp_point: Callable[[Parts], np.ndarray], grip: float) -> tuple[Waypoint, ...]:
    """Reach over ``grasp_point`` on the lying peg, descend with the gripper down and across it, close to ``grip``.

    The grasp remembers the TCP orientation it ended with as ``grasp_quat``.
    """
    def above(dz: float) -> Callable[[Parts], np.ndarray]:
        return lambda parts: grasp_point(parts) + np.array([0.0, 0.0, dz])

    return (
        Waypoint("above", above(0.06), OPEN, tolerance=0.02, orientation=_down_grasp, angle_tolerance=0.2),
        Waypoint("descend", above(0.0), OPEN, tolerance=0.006, orientation=_down_grasp),
        Waypoint("grasp", above(0.0), grip, tolerance=1.0, settle=3, done=_holding,
                 remember=lambda parts: {"grasp_quat": parts["tcp_quat"]}),
    )


def _lift_peg_plan() -> tuple[Waypoint, ...]:
    def grasp_point(parts: Parts) -> np.ndarray:
        """Off-centre towards the far end (so the peg swings head-up), but within reach of the arm."""
        axis = _peg_axis(parts)
        axis = axis if axis[0] >= 0 else -axis
        reach = _REACH - float(np.hypot(*parts["peg_pos"][:2]))
        return parts["peg_pos"] + float(np.clip(reach, 0.04, _LIFT_GRASP_OFFSET)) * axis

    def tilted(parts: Parts) -> np.ndarray:
        return quat_multiply(quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -_LIFT_TILT), parts["grasp_quat"])

    def lowered(parts: Parts) -> np.ndarray:
        """Down by the height the peg's centre has above its standing height."""
        return parts["tcp_pos"] - np.array([0.0, 0.0, parts["peg_pos"][2] - _LIFT_HALF_LENGTH])

    def straightened(parts: Parts) -> np.ndarray:
        """The TCP orientation that turns the held peg's axis to vertical."""
        axis = _peg_axis(parts)
        axis = axis if axis[2] >= 0 else -axis
        turn = np.cross(axis, [0.0, 0.0, 1.0])
        angle = float(np.arcsin(min(np.linalg.norm(turn), 1.0)))
        if angle < 1e-6:
            return parts["tcp_quat"]
        return quat_multiply(quat_from_axis_angle(turn, angle), parts["tcp_quat"])

    def upright(parts: Parts) -> bool:
        return abs(_peg_axis(parts)[2]) > 0.999 and parts["peg_pos"][2] < _LIFT_HALF_LENGTH + 0.004

    return (
        *_grasp_peg(grasp_point, _LIFT_GRIP),
        Waypoint("lift", lambda parts: np.array([*parts["tcp_pos"][:2], 0.27]), _LIFT_GRIP, tolerance=0.02,
                 orientation=tilted, angle_tolerance=0.3),
        Waypoint("straighten", lambda parts: parts["tcp_pos"], _LIFT_GRIP, tolerance=1.0, orientation=straightened,
                 angle_tolerance=0.03),
        Waypoint("stand", lowered, _LIFT_GRIP, tolerance=0.0, orientation=straightened, done=upright),
        Waypoint("release", lambda parts: parts["tcp_pos"], OPEN, tolerance=1.0, settle=2),
        Waypoint("retreat", lambda parts: parts["tcp_pos"] + np.array([0.0, 0.0, 0.05]), OPEN, tolerance=0.0,
                 max_steps=10**6),
    )


def _tcp_holding_peg_at(parts: Parts, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The TCP pose that puts the held peg at ``(pos, quat)``, keeping the peg where it now sits in the gripper."""
    to_peg = quat_conjugate(parts["peg_quat"])
    offset = quat_rotate(to_peg, parts["tcp_pos"] - parts["peg_pos"])
    return pos + quat_rotate(quat, offset), quat_multiply(quat, quat_multiply(to_peg, parts["tcp_quat"]))


def _carry_peg(target: Callable[[Parts], tuple[np.ndarray, np.ndarray]]) -> dict[str, Callable[[Parts], np.ndarray]]:
    """``position`` and ``orientation`` of a waypoint that moves the held peg to the pose ``target(parts)``."""
    return {"position": lambda parts: _tcp_holding_peg_at(parts, *target(parts))[0],
            "orientation": lambda parts: _tcp_holding_peg_at(parts, *target(parts))[1]}


def _peg_insert_plan() -> tuple[Waypoint, ...]:
    """Grasp the peg behind its centre, lift it, line it up in front of the hole and push it in along the hole axis.

    The peg's head is its +x end; the hole's axis is its +x axis, and the peg is in once its head is within
    0.015 m of the hole's centre, about half-way through the box (whose entry face is at x = -half length).
    Every carrying phase servos the peg's own pose, so a peg that slips in the gripper is still lined up; the
    final phases use a higher gain, against the sag that the peg's weight gives the arm. The grasp is
    ``_INSERT_GRASP_BACK`` behind the centre: far enough for the wrist camera, which sits up to 6 cm in front
    of the TCP, to stay clear of the box at the end, close enough for the grip to hold the peg level. Where the
    hole is far out and turned away from the robot, the pose in front of it is at the edge of the arm's reach
    and the arm can stall there (seed 15 of 0..19).
    """
    def grasp_point(parts: Parts) -> np.ndarray:
        return parts["peg_pos"] - _INSERT_GRASP_BACK * _peg_axis(parts)

    def hole_axis(parts: Parts) -> np.ndarray:
        return quat_rotate(parts["hole_quat"], np.array([1.0, 0.0, 0.0]))

    def head_on_axis(depth: Callable[[Parts], float]) -> Callable[[Parts], tuple[np.ndarray, np.ndarray]]:
        """The peg lined up with the hole, its head ``depth(parts)`` m along the axis from the hole's centre."""
        return lambda parts: (parts["hole_pos"] + (depth(parts) - parts["peg_half_size"][0]) * hole_axis(parts),
                              parts["hole_quat"])

    def in_front(gap: float) -> Callable[[Parts], float]:
        return lambda parts: -parts["peg_half_size"][0] - gap

    def pushed_in(parts: Parts) -> float:
        """``_INSERT_STEP`` deeper than the head is now (so the insertion is slow), up to ``_INSERT_DEPTH``.

        Outside the box the head only advances while it is within ``_INSERT_LATERAL`` m of the axis.
        """
        head = quat_rotate(quat_conjugate(parts["hole_quat"]),
                           parts["peg_pos"] + parts["peg_half_size"][0] * _peg_axis(parts) - parts["hole_pos"])
        inside = head[0] > -parts["peg_half_size"][0]
        advance = _INSERT_STEP if inside or np.max(np.abs(head[1:])) <= _INSERT_LATERAL else 0.0
        return min(float(head[0]) + advance, _INSERT_DEPTH)

    def lifted(parts: Parts) -> tuple[np.ndarray, np.ndarray]:
        return np.array([*parts["peg_pos"][:2], parts["hole_pos"][2]]), parts["peg_quat"]

    return (
        *_grasp_peg(grasp_point, CLOSED),
        Waypoint("lift", gripper=CLOSED, tolerance=0.02, **_carry_peg(lifted), angle_tolerance=0.2),
        Waypoint("approach", gripper=CLOSED, tolerance=0.02, **_carry_peg(head_on_axis(in_front(_INSERT_APPROACH))),
                 angle_tolerance=0.1),
        Waypoint("align", gripper=CLOSED, tolerance=0.002, **_carry_peg(head_on_axis(in_front(_INSERT_GAP))),
                 angle_tolerance=0.02, settle=1, gain=_INSERT_GAIN),
        Waypoint("insert", gripper=CLOSED, tolerance=0.0, **_carry_peg(head_on_axis(pushed_in)), max_steps=10**6,
                 gain=_INSERT_GAIN),
    )


#: Peg insertion: grasp this far (m) behind the peg's centre; line the head up first ``_INSERT_APPROACH``
#: then ``_INSERT_GAP`` m in front of the box; push it in ``_INSERT_STEP`` m ahead of where it is, once
#: within ``_INSERT_LATERAL`` m of the axis, up to ``_INSERT_DEPTH`` m from the hole's centre (success needs
#: -0.015 m; going no deeper keeps the wrist camera clear of the box).
_INSERT_GRASP_BACK, _INSERT_APPROACH, _INSERT_GAP, _INSERT_STEP, _INSERT_DEPTH = 0.06, 0.05, 0.01, 0.01, -0.005
_INSERT_LATERAL, _INSERT_GAIN = 0.0015, 3.0
_LIFT_GRASP_OFFSET, _LIFT_TILT, _LIFT_GRIP, _LIFT_HALF_LENGTH = 0.09, 1.0, -0.6, 0.12
#: How far from the robot base (m, horizontally) the TCP reliably reaches down to the table.
_REACH = 0.77

_PLANS: dict[str, Callable[[], tuple[Waypoint, ...]]] = {
    "lift_peg": _lift_peg_plan,
    "peg_insert": _peg_insert_plan,
    "pick": _pick_plan,
    "push": _slide_plan(1.0),
    "pull": _slide_plan(-1.0),
    "stack": _stack_plan,
}
