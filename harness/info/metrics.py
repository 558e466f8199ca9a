"""The eight windowed information metrics: ids, meaning, and how each maps onto the kernels.

Samples inside a window of n consecutive pairs (s_i, a_i): same-step metrics
use all n pairs; next-step metrics use the n - 1 consecutive pairs
(s_i, a_i, s_{i+1}, a_{i+1}) inside the window.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

STATE, ACTION = 0, 1
#: Estimator kinds and the "no part" marker, as the compiled kernels read them.
ENTROPY, MUTUAL_INFORMATION = 0, 1
NO_PART = -1


@dataclass(frozen=True)
class MetricSpec:
    """One metric: an entropy of ``x`` or a mutual information between ``x`` and ``y``.

    Each space is a tuple of ``(variable, shift)`` parts: variable 0 = state,
    1 = action; shift 1 = the next step.
    """

    id: str
    quantity: str
    x: tuple[tuple[int, int], ...]
    y: tuple[tuple[int, int], ...] = ()

    @property
    def kind(self) -> int:
        return ENTROPY if not self.y else MUTUAL_INFORMATION

    @property
    def next_step(self) -> int:
        return int(any(shift for _, shift in self.x + self.y))


_SPECS = (
    MetricSpec("h_s", "H(S_t)", ((STATE, 0),)),
    MetricSpec("h_a", "H(A_t)", ((ACTION, 0),)),
    MetricSpec("i_s_a", "I(S_t;A_t)", ((STATE, 0),), ((ACTION, 0),)),
    MetricSpec("i_a_s1", "I(A_t;S_{t+1})", ((ACTION, 0),), ((STATE, 1),)),
    MetricSpec("i_as_s1", "I(A_t,S_t;S_{t+1})", ((ACTION, 0), (STATE, 0)), ((STATE, 1),)),
    MetricSpec("i_ss1_a", "I(S_t,S_{t+1};A_t)", ((STATE, 0), (STATE, 1)), ((ACTION, 0),)),
    MetricSpec("i_s_s1", "I(S_t;S_{t+1})", ((STATE, 0),), ((STATE, 1),)),
    MetricSpec("i_a_a1", "I(A_t;A_{t+1})", ((ACTION, 0),), ((ACTION, 1),)),
)
SPECS: dict[str, MetricSpec] = {spec.id: spec for spec in _SPECS}
#: The eight metric ids, in the paper's order.
METRICS: tuple[str, ...] = tuple(SPECS)
#: The Tri-Info signals.
TRIPLET: tuple[str, ...] = ("h_a", "i_a_a1", "i_ss1_a")


def check_metrics(metrics: Sequence[str]) -> tuple[str, ...]:
    """The metric ids as a tuple, after checking each is known and none repeats."""
    metrics = tuple(metrics)
    unknown = [m for m in metrics if m not in SPECS]
    if unknown or not metrics:
        raise ValueError(f"unknown metric id(s) {unknown}; choose from {list(METRICS)}" if unknown
                         else "metrics must name at least one metric")
    if len(set(metrics)) != len(metrics):
        raise ValueError(f"metrics repeat an id: {list(metrics)}")
    return metrics


@dataclass(frozen=True)
class KernelPlan:
    """The metrics of a request as the int arrays the kernels read.

    ``space_parts`` lists the distinct spaces the metrics need (each a set of
    ``(variable, shift)`` parts); metric ``q`` estimates over spaces
    ``x_space[q]`` and ``y_space[q]`` (equal for an entropy).
    """

    kinds: np.ndarray
    space_parts: np.ndarray
    x_space: np.ndarray
    y_space: np.ndarray
    next_step: np.ndarray
    entropy_variable: np.ndarray


def kernel_plan(metrics: Sequence[str]) -> KernelPlan:
    """Encode ``metrics`` for :func:`harness.info.kernels.window_metrics`."""
    specs = [SPECS[m] for m in check_metrics(metrics)]
    spaces: list[tuple[tuple[int, int], ...]] = []

    def space_index(parts: tuple[tuple[int, int], ...]) -> int:
        key = tuple(sorted(parts))
        if key not in spaces:
            spaces.append(key)
        return spaces.index(key)

    x_space = [space_index(spec.x) for spec in specs]
    y_space = [space_index(spec.y) if spec.y else x for spec, x in zip(specs, x_space)]
    space_parts = np.full((len(spaces), 2, 2), NO_PART, dtype=np.int64)
    for index, parts in enumerate(spaces):
        space_parts[index, :len(parts)] = parts
    return KernelPlan(kinds=np.array([s.kind for s in specs], dtype=np.int64), space_parts=space_parts,
                      x_space=np.array(x_space, dtype=np.int64), y_space=np.array(y_space, dtype=np.int64),
                      next_step=np.array([s.next_step for s in specs], dtype=np.int64),
                      entropy_variable=np.array([s.x[0][0] for s in specs], dtype=np.int64))
