"""Noise on the expert's executed actions while its clean actions are recorded: demonstrations that teach recovery.

A learned policy that imitates an open-loop expert (the ALOHA expert replays a
plan made at the first step) only ever sees states on the expert's own path;
once its small errors carry it off that path it has no data there, and the
errors compound. Perturbing what the expert *executes*, while the
demonstration records what it *commanded*, puts states beside the path into
the data, each labelled with the action that heads back to the plan (the
ALOHA actions are absolute joint targets). This is noise injection into the
supervisor, as in DART (Laskey et al., 2017).

:class:`DemoNoise` is the recipe: an Ornstein–Uhlenbeck process on every action
entry, with stationary standard deviation ``std`` (normalised action units)
and correlation time ``correlation_steps`` (1 gives independent noise per
step). :class:`NoisyExecution` applies it to an environment, seeded by each
episode's seed, so the same demonstrations are recorded every time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

#: Mixed into each episode's seed so that the noise stream is not the environment's own.
_NOISE_STREAM = 0x5EED_D0A7


@dataclass(frozen=True)
class DemoNoise:
    """Correlated Gaussian noise on executed actions: stationary ``std`` and correlation time in steps."""

    std: float
    correlation_steps: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.std) and self.std >= 0):
            raise ValueError(f"demonstration noise std must be a finite number >= 0, got {self.std}")
        if not (np.isfinite(self.correlation_steps) and self.correlation_steps >= 1):
            raise ValueError(f"demonstration noise correlation_steps must be >= 1, got {self.correlation_steps}")

    @property
    def carry(self) -> float:
        """The part of one step's noise kept at the next step, exp(-1 / correlation_steps) (0 at one step)."""
        return 0.0 if self.correlation_steps == 1 else float(np.exp(-1.0 / self.correlation_steps))


class NoisyExecution(gymnasium.ActionWrapper):
    """Executes ``action + noise`` (clipped to the action space) where the caller records ``action``."""

    def __init__(self, env: gymnasium.Env, noise: DemoNoise) -> None:
        super().__init__(env)
        if not isinstance(env.action_space, gymnasium.spaces.Box):
            raise TypeError(f"demonstration noise needs a Box action space, got {env.action_space}")
        self.noise = noise
        self._rng = np.random.default_rng(_NOISE_STREAM)
        self._offset = np.zeros(env.action_space.shape)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Reset the environment and start the noise afresh from ``seed``'s own stream (stationary at step 0)."""
        if seed is not None:
            self._rng = np.random.default_rng([_NOISE_STREAM, seed])
        self._offset = self.noise.std * self._rng.standard_normal(self.env.action_space.shape)
        return self.env.reset(seed=seed, options=options)

    def action(self, action: np.ndarray) -> np.ndarray:
        """The executed action: the commanded one plus this step's noise; the noise then moves one step."""
        space = self.env.action_space
        executed = np.clip(np.asarray(action, dtype=np.float64) + self._offset, space.low, space.high)
        carry = self.noise.carry
        fresh = self._rng.standard_normal(self._offset.shape)
        self._offset = carry * self._offset + np.sqrt(1.0 - carry**2) * self.noise.std * fresh
        return executed.astype(space.dtype)
