"""Domain randomisation options, sampled once per episode from the episode seed.

Pass ``randomize={"friction": (0.5, 1.5), "object_mass": (0.5, 2.0), "damping": (0.0, 2.0),
"object_shift": 0.03, "camera_shift": 0.05}`` (any subset) to ``harness.make_env``:

- ``friction``: a factor on the task objects' friction coefficients (static and dynamic);
- ``object_mass``: a factor on the task objects' masses;
- ``damping``: the objects' linear and angular damping (1/s), drawn from the range;
- ``object_shift``: the half-width (m) of a uniform horizontal shift of the whole task layout
  (objects and goals together), which widens the initial-pose range without breaking the task;
- ``camera_shift``: the half-width (m) of a uniform shift of the camera position (rendered observations).

Every value is drawn on every reset whether used or not, so enabling one option
does not change the draws of another.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, Union

import numpy as np


@dataclass(frozen=True)
class RandomizationSample:
    """The values drawn for one episode; the defaults leave the simulator's nominal physics."""

    friction_scale: float = 1.0
    mass_scale: float = 1.0
    damping: float | None = None
    layout_shift: np.ndarray = field(default_factory=lambda: np.zeros(2))
    camera_shift: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class Randomization:
    """Ranges to draw from; ``None`` or 0 leaves that property nominal."""

    friction: tuple[float, float] | None = None
    object_mass: tuple[float, float] | None = None
    damping: tuple[float, float] | None = None
    object_shift: float = 0.0
    camera_shift: float = 0.0

    def __post_init__(self) -> None:
        for name in ("friction", "object_mass", "damping"):
            value = getattr(self, name)
            if value is None:
                continue
            low, high = (float(v) for v in value)
            if not 0 <= low <= high or (name != "damping" and low == 0):
                raise ValueError(f"randomize option {name!r} must be a range (low, high) with "
                                 f"{'0 <=' if name == 'damping' else '0 <'} low <= high, got {value!r}")
            object.__setattr__(self, name, (low, high))
        for name in ("object_shift", "camera_shift"):
            if float(getattr(self, name)) < 0:
                raise ValueError(f"randomize option {name!r} is a half-width in m and must be >= 0")

    @classmethod
    def coerce(cls, value: RandomizationLike) -> Randomization:
        """A :class:`Randomization` from ``None``, an instance or a mapping of its options."""
        if value is None:
            return cls()
        if isinstance(value, Randomization):
            return value
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise ValueError(f"unknown randomize option(s) {', '.join(map(repr, unknown))}; known: {', '.join(known)}")
        return cls(**value)

    def sample(self, rng: np.random.Generator) -> RandomizationSample:
        """Draw this episode's values (always the same number of draws, see the module docstring)."""
        friction, mass, damping = rng.random(3)
        layout, camera = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 3)
        return RandomizationSample(
            friction_scale=_within(self.friction, friction, 1.0),
            mass_scale=_within(self.object_mass, mass, 1.0),
            damping=None if self.damping is None else _within(self.damping, damping, 0.0),
            layout_shift=layout * float(self.object_shift),
            camera_shift=camera * float(self.camera_shift),
        )


RandomizationLike = Union[None, Randomization, Mapping[str, Any]]


def _within(bounds: tuple[float, float] | None, unit: float, nominal: float) -> float:
    if bounds is None:
        return nominal
    return bounds[0] + unit * (bounds[1] - bounds[0])
