"""The plugin interface: every pluggy hookspec of failbench, gathered in this one module.

A plugin is any importable module (or object) that implements some of these
hooks with :data:`hookimpl`. It is found through the ``failbench`` entry-point
group, the same way for built-in and third-party plugins::

    # pyproject.toml of a third-party package
    [project.entry-points.failbench]
    my_detectors = "my_package.failbench_plugin"

    # my_package/failbench_plugin.py
    from harness.plugins import PluginSpec, hookimpl

    @hookimpl
    def failbench_register_detectors():
        return [PluginSpec("my-detector", "my_package.detector:MyDetector", requires=("action_emb",))]

Keep the plugin module light: ``target`` is a ``"module:attribute"`` string
that is imported only when the plugin is used, so listing plugins never
imports torch, sapien or lerobot.

Four kinds register this way: detectors, environments, policies (a policy
that trains here names its ``trainer``) and report sections (a detector
family's own tables, :mod:`harness.report.sections`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pluggy

PROJECT_NAME = "failbench"
#: The entry-point group plugins register under.
ENTRY_POINT_GROUP = "failbench"
#: The registry kinds, with the hook that fills each.
KIND_HOOKS: dict[str, str] = {
    "detectors": "failbench_register_detectors",
    "envs": "failbench_register_envs",
    "policies": "failbench_register_policies",
    "report_sections": "failbench_register_report_sections",
}

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


#: The roles of a reference detector (``PluginSpec.reference``): the protocol's ceiling and its floor.
REFERENCE_ROLES = ("ceiling", "floor")


@dataclass(frozen=True)
class PluginSpec:
    """What a plugin offers under one id.

    Attributes:
        id: the registry id: ``tri-info`` for a detector, ``simulator:Task``
            for an environment, ``lerobot-act`` for a policy.
        target: the factory, as ``"module:attribute"`` (imported lazily) or
            the object itself. A detector or policy factory is called with the
            user's parameters; an environment factory builds an
            :class:`~harness.contracts.EnvPlugin` whose ``make`` gets the task.
        requires: rollout fields a detector needs (``action_emb``,
            ``sampled_chunks``, ...), shown by ``failbench list``.
        dependencies: importable module names the plugin needs (``torch``,
            ``sapien``); checked without importing them.
        summary: one line for ``failbench list``.
        defaults: keyword arguments passed to the factory unless overridden.
        floor: for a detector, the id of its sanity floor: a simpler detector on the same information
            that it must do at least as well as (``tri-info``'s is ``tri-info-summary``). The report
            compares the two on every protocol where both ran and flags where the floor is higher.
        floor_match: for a detector with a floor, the parameters on which a floor cell must agree with
            the detector's cell to be its floor (``tri-info``'s: ``metrics``, so a single-metric variant
            is judged against the floor on that metric); default none: any floor cell of the protocol
            and seed, the one run at the floor's defaults first.
        ood_params: for a detector, parameters used under out-of-distribution protocols (every kind
            but in-domain) unless the matrix sets them (Tri-Info's smaller GRU and refitted
            projections of an unseen source).
        trainer: for a policy, the function ``failbench train-policy`` calls to record demonstrations
            and train a checkpoint (``"module:function"``, imported when used; see
            :func:`harness.train_policy`); None for a policy that is not trained here.
        code: for a detector, the modules or packages whose source its scores depend on (default: the
            package of ``target``). Their hash is part of every cell's key, so edited code never reuses
            the results of the old code (see :mod:`harness.provenance`).
        reference: for a detector that frames the others rather than competes with them, its role
            (:data:`REFERENCE_ROLES`): ``"ceiling"`` (what the data allow, e.g. a detector on privileged
            state that no deployed robot has) or ``"floor"`` (no information). The report measures every
            other detector's AUC as the share of the ceiling-over-floor gap it closes, and leaderboards
            list references after the detectors they rank.
    """

    id: str
    target: str | Callable[..., Any]
    requires: tuple[str, ...] = ()
    dependencies: tuple[str, ...] = ()
    summary: str = ""
    defaults: dict[str, Any] = field(default_factory=dict)
    floor: str | None = None
    code: tuple[str, ...] = ()
    floor_match: tuple[str, ...] = ()
    ood_params: dict[str, Any] = field(default_factory=dict)
    trainer: str | Callable[..., Any] | None = None
    reference: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id or self.id != self.id.strip():
            raise ValueError(f"plugin id must be a non-empty string without surrounding spaces, got {self.id!r}")
        if isinstance(self.target, str) and ":" not in self.target:
            raise ValueError(f"plugin {self.id!r}: target must look like 'module:attribute', got {self.target!r}")
        object.__setattr__(self, "requires", tuple(self.requires))
        object.__setattr__(self, "dependencies", tuple(self.dependencies))
        object.__setattr__(self, "code", tuple(self.code))
        object.__setattr__(self, "floor_match", tuple(self.floor_match))
        if isinstance(self.trainer, str) and ":" not in self.trainer:
            raise ValueError(f"plugin {self.id!r}: trainer must look like 'module:function', got {self.trainer!r}")
        if self.reference is not None and self.reference not in REFERENCE_ROLES:
            raise ValueError(f"plugin {self.id!r}: reference must be one of {REFERENCE_ROLES} or None, got "
                             f"{self.reference!r}")


@hookspec
def failbench_register_detectors() -> list[PluginSpec]:
    """Return the detectors this plugin provides (objects with ``fit``/``score``, see ``harness.contracts``)."""


@hookspec
def failbench_register_envs() -> list[PluginSpec]:
    """Return the environments this plugin provides, one spec per ``simulator:Task`` id."""


@hookspec
def failbench_register_policies() -> list[PluginSpec]:
    """Return the policies this plugin provides (``trainer`` names how ``failbench train-policy`` trains one)."""


@hookspec
def failbench_register_report_sections() -> list[PluginSpec]:
    """Return the report sections this plugin contributes: each ``target`` a
    :class:`~harness.report.sections.ReportSection` subclass, built by ``failbench report`` when one of the
    detectors it names ran."""
