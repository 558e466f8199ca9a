"""Seeded, combinable failure injection with ground-truth labels.

An :class:`Injection` names a mode and, optionally, its onset step, magnitude,
duration (steps) and variant; what is left out is drawn per episode from the
injection's own random stream, so the same seed gives the same injection.
Modes (magnitude units in brackets, defaults in :data:`DEFAULTS`):

- ``freeze``: for ``duration`` steps the arm is commanded to stay where it was at
  the onset, the gripper command held (variant ``zero``: a zero motion command
  under delta control, the onset's joint positions under joint-position control),
  or the last action before the onset is repeated (``hold``).
- ``drift``: a random walk added to the motion commands, growing from the onset
  [per-step standard deviation, normalised action units].
- ``phantom_grasp``: gripper commands are ignored, so a grasp never closes
  (variant ``ignore``; onset = first ignored command), or the grip force is cut
  once the object is held, so it slips (``slip``) [fraction of force removed].
  The policy carries on as if it held the object.
- ``drop``: the gripper is forced open from the first step at or after the onset
  at which the object is held.
- ``knock``: the main object is teleported once, horizontally in a random
  direction [distance in m].
- ``obs_noise``: Gaussian noise on ``state`` and ``env_state`` [std in m / rad / m·s⁻¹].
- ``obs_delay``: observations arrive late [delay in steps].
- ``visual_shift``: the camera image changes brightness and shifts, as after a
  lighting change and a camera bump [relative brightness change; shift = 20 px
  per unit]. Needs ``obs_mode="rgb"``.

Gripper commands are the action entries the embodiment names (the last one on
the Panda, entries 6 and 13 on ALOHA); the other entries are motion commands.

An injection does not guarantee a failure: the outcome label is always the
task's own success. The labels record what was actually applied: the
``failure_mode`` (modes joined by ``+`` in order of onset, ``"none"`` if none
was applied yet) and the ``failure_onset`` step (the first step whose action
or observation was altered).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Union

import numpy as np

if TYPE_CHECKING:
    from plugins.envs.convention import Simulation

#: The modes, in the order they are applied within a step (a knock first, then the action filters).
MODES: tuple[str, ...] = ("knock", "freeze", "drift", "phantom_grasp", "drop", "obs_delay", "obs_noise",
                          "visual_shift")
_SHIFT_PIXELS_PER_UNIT = 20


@dataclass(frozen=True)
class ModeDefaults:
    """Per-mode defaults: onset and duration as fractions of the step limit (drawn uniformly), a magnitude."""

    onset: tuple[float, float] = (0.2, 0.5)
    duration: tuple[float, float] | None = None
    magnitude: float | None = None
    variants: tuple[str, ...] = ()


DEFAULTS: dict[str, ModeDefaults] = {
    "freeze": ModeDefaults(duration=(0.2, 0.4), variants=("zero", "hold")),
    "drift": ModeDefaults(magnitude=0.1),
    "phantom_grasp": ModeDefaults(onset=(0.0, 0.0), magnitude=0.95, variants=("ignore", "slip")),
    "drop": ModeDefaults(),
    "knock": ModeDefaults(magnitude=0.08),
    "obs_noise": ModeDefaults(magnitude=0.02),
    "obs_delay": ModeDefaults(magnitude=3),
    "visual_shift": ModeDefaults(magnitude=0.3),
}


@dataclass(frozen=True)
class Injection:
    """One failure mode to inject; ``None`` fields are drawn or defaulted per episode (see :data:`DEFAULTS`)."""

    mode: str
    onset: int | None = None
    magnitude: float | None = None
    duration: int | None = None
    variant: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown failure mode {self.mode!r}; modes are {', '.join(MODES)} (or 'none')")
        if self.onset is not None and self.onset < 0:
            raise ValueError(f"{self.mode}: onset must be >= 0, got {self.onset}")
        if self.duration is not None and self.duration < 1:
            raise ValueError(f"{self.mode}: duration must be >= 1 step, got {self.duration}")
        if self.magnitude is not None and self.magnitude < 0:
            raise ValueError(f"{self.mode}: magnitude must be >= 0, got {self.magnitude}")
        variants = DEFAULTS[self.mode].variants
        if self.variant is not None and self.variant not in variants:
            raise ValueError(f"{self.mode}: unknown variant {self.variant!r}; "
                             f"variants are {', '.join(variants) or 'none'}")


InjectionLike = Union[None, str, Injection, Mapping[str, Any], Sequence[Union[str, Injection, Mapping[str, Any]]]]


def parse_injections(spec: InjectionLike) -> tuple[Injection, ...]:
    """Injections from ``None``/``"none"``, ``"drop"``, ``"freeze:onset=10:duration=5,knock"``, dicts or lists."""
    if spec is None:
        return ()
    if isinstance(spec, Injection):
        return (spec,)
    if isinstance(spec, Mapping):
        return (Injection(**spec),)
    if isinstance(spec, str):
        parts = [part.strip() for part in spec.split(",") if part.strip()]
        return tuple(injection for part in parts for injection in _parse_one(part))
    return tuple(injection for item in spec for injection in parse_injections(item))


def _parse_one(text: str) -> tuple[Injection, ...]:
    mode, *settings = text.split(":")
    if mode == "none":
        if settings:
            raise ValueError(f"injection 'none' takes no settings, got {text!r}")
        return ()
    values: dict[str, Any] = {}
    for setting in settings:
        key, sep, value = setting.partition("=")
        if not sep or key not in ("onset", "magnitude", "duration", "variant"):
            raise ValueError(f"bad injection setting {setting!r} in {text!r}; "
                             "use onset=N, magnitude=X, duration=N or variant=NAME")
        values[key] = value if key == "variant" else (float(value) if key == "magnitude" else int(value))
    return (Injection(mode, **values),)


@dataclass
class _Active:
    """One injection resolved for the current episode."""

    spec: Injection
    rng: np.random.Generator
    onset: int
    end: int | None
    magnitude: float
    variant: str | None
    applied_at: int | None = None
    scratch: dict[str, Any] = field(default_factory=dict)

    def window(self, t: int) -> bool:
        return t >= self.onset and (self.end is None or t < self.end)

    def describe(self) -> dict[str, Any]:
        return {**asdict(self.spec), "onset": self.onset, "magnitude": self.magnitude, "variant": self.variant,
                "duration": None if self.end is None else self.end - self.onset, "applied_at": self.applied_at}


class Injector:
    """Applies a set of injections to one env's actions and observations, and keeps their labels."""

    def __init__(self, injections: Sequence[Injection], *, rendering: bool, where: str,
                 grippers: Sequence[int] = (-1,)) -> None:
        modes = [injection.mode for injection in injections]
        duplicated = sorted({mode for mode in modes if modes.count(mode) > 1})
        if duplicated:
            raise ValueError(f"{where}: each failure mode may be injected once, got {', '.join(duplicated)} twice")
        if "visual_shift" in modes and not rendering:
            raise ValueError(f"{where}: visual_shift alters camera images; make the env with obs_mode='rgb'")
        self.injections = tuple(sorted(injections, key=lambda injection: MODES.index(injection.mode)))
        self.grippers = tuple(int(dim) for dim in grippers)
        self._active: list[_Active] = []
        self._max_steps = 0
        self._last_action: np.ndarray | None = None
        self._history: deque[dict[str, np.ndarray]] = deque()

    def reset(self, seed: np.random.SeedSequence, max_steps: int) -> None:
        """Resolve onsets, durations and magnitudes for a new episode from ``seed``."""
        self._max_steps = max_steps
        self._last_action = None
        self._history.clear()
        self._active = [self._resolve(spec, np.random.default_rng(child), max_steps)
                        for spec, child in zip(self.injections, seed.spawn(len(self.injections)))]

    @staticmethod
    def _resolve(spec: Injection, rng: np.random.Generator, max_steps: int) -> _Active:
        defaults = DEFAULTS[spec.mode]
        onset = spec.onset if spec.onset is not None else _draw_steps(rng, defaults.onset, max_steps)
        if spec.duration is not None:
            duration: int | None = spec.duration
        elif defaults.duration is not None:
            duration = max(1, _draw_steps(rng, defaults.duration, max_steps))
        else:
            duration = 1 if spec.mode == "knock" else None
        magnitude = spec.magnitude if spec.magnitude is not None else defaults.magnitude
        variant = spec.variant or (defaults.variants[0] if defaults.variants else None)
        return _Active(spec, rng, onset, None if duration is None else onset + duration,
                       float(magnitude or 0.0), variant)

    # -- the two hooks ----------------------------------------------------------------------------
    def alter_action(self, t: int, action: np.ndarray, sim: Simulation) -> np.ndarray:
        """The action the simulator executes at step ``t`` instead of the policy's ``action``."""
        action = action.copy()
        grippers = list(self.grippers)
        motion = np.setdiff1d(np.arange(action.size), np.asarray(grippers) % action.size)
        for active in self._active:
            mode = active.spec.mode
            if mode == "knock":
                if t == active.onset:
                    angle = active.rng.uniform(0, 2 * np.pi)
                    sim.displace_object(active.magnitude * np.array([np.cos(angle), np.sin(angle), 0.0]))
                    self._mark(active, t)
            elif mode == "freeze":
                if active.window(t):
                    if "held" not in active.scratch:
                        held = (self._last_action if self._last_action is not None else action).copy()
                        if active.variant == "zero":
                            held = sim.hold_action(held)
                        active.scratch["held"] = held
                    action = active.scratch["held"].copy()
                    self._mark(active, t)
            elif mode == "drift":
                if active.window(t):
                    offset = active.scratch.get("offset", np.zeros(motion.size))
                    offset = offset + active.rng.normal(0.0, active.magnitude, offset.shape)
                    active.scratch["offset"] = offset
                    action[motion] = np.clip(action[motion] + offset, -1.0, 1.0)
                    self._mark(active, t)
            elif mode == "phantom_grasp":
                self._phantom_grasp(active, t, action, sim, grippers)
            elif mode == "drop":
                if "end" not in active.scratch and t >= active.onset and sim.is_grasping():
                    active.scratch["end"] = None if active.spec.duration is None else t + active.spec.duration
                if "end" in active.scratch and (active.scratch["end"] is None or t < active.scratch["end"]):
                    action[grippers] = 1.0
                    self._mark(active, t)
        self._last_action = action.copy()
        return action

    def _phantom_grasp(self, active: _Active, t: int, action: np.ndarray, sim: Simulation,
                       grippers: list[int]) -> None:
        if not active.window(t):
            return
        if active.variant == "slip":
            if active.applied_at is None and sim.is_grasping():
                sim.set_grip_force_scale(1.0 - active.magnitude)
                self._mark(active, t)
            return
        held = active.scratch.setdefault("gripper", np.ones(len(grippers)) if self._last_action is None
                                         else self._last_action[grippers].astype(np.float64))
        if np.max(np.abs(action[grippers] - held)) > 0.1:
            self._mark(active, t)
        action[grippers] = held

    def corrupt_observation(self, t: int, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation the policy sees at step ``t`` instead of the true ``obs``."""
        delay = next((a for a in self._active if a.spec.mode == "obs_delay"), None)
        if delay is not None:
            self._history.append(obs)
            while len(self._history) > int(delay.magnitude) + 1:
                self._history.popleft()
            if delay.window(t) and int(delay.magnitude) > 0 and t > 0:
                obs = self._history[0]
                self._mark(delay, t)
        for active in self._active:
            if not active.window(t):
                continue
            if active.spec.mode == "obs_noise":
                obs = dict(obs)
                for key in ("state", "env_state"):
                    noise = active.rng.normal(0.0, active.magnitude, obs[key].shape)
                    obs[key] = (obs[key] + noise).astype(np.float32)
                self._mark(active, t)
            elif active.spec.mode == "visual_shift" and "rgb" in obs:
                obs = dict(obs)
                obs["rgb"] = self._shift_image(active, obs["rgb"])
                self._mark(active, t)
        return obs

    @staticmethod
    def _shift_image(active: _Active, image: np.ndarray) -> np.ndarray:
        if "gain" not in active.scratch:
            active.scratch["gain"] = 1.0 + active.magnitude * active.rng.choice([-1.0, 1.0])
            angle = active.rng.uniform(0, 2 * np.pi)
            pixels = active.magnitude * _SHIFT_PIXELS_PER_UNIT
            active.scratch["shift"] = (int(round(pixels * np.sin(angle))), int(round(pixels * np.cos(angle))))
        shifted = np.roll(image, active.scratch["shift"], axis=(0, 1)).astype(np.float32) * active.scratch["gain"]
        return np.clip(shifted, 0, 255).astype(np.uint8)

    def _mark(self, active: _Active, t: int) -> None:
        if active.applied_at is None and t < self._max_steps:
            active.applied_at = t

    # -- labels -----------------------------------------------------------------------------------
    def labels(self) -> dict[str, Any]:
        """``failure_mode``, ``failure_onset`` and per-injection details, as recorded so far."""
        applied = sorted((a for a in self._active if a.applied_at is not None), key=lambda a: a.applied_at)
        return {
            "failure_mode": "+".join(a.spec.mode for a in applied) or "none",
            "failure_onset": applied[0].applied_at if applied else None,
            "injections": [a.describe() for a in self._active],
        }


def _draw_steps(rng: np.random.Generator, fractions: tuple[float, float], max_steps: int) -> int:
    low, high = (int(round(f * max_steps)) for f in fractions)
    return int(rng.integers(low, high + 1))
