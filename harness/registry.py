"""Lazy registries of detectors, environments and policies, filled from entry points through pluggy.

Nothing heavy is imported until a plugin is made: loading the registry imports
only the light plugin modules named by entry points, and each plugin's
``target`` is imported by :meth:`Registry.make`. A plugin that fails to load is
recorded as broken with its error and the others keep working; two plugins
claiming one id are both recorded, and making that id names both sources.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from harness import plugins as hookspecs
from harness.errors import DuplicatePluginError, PluginUnavailableError, UnknownPluginError
from harness.plugins import ENTRY_POINT_GROUP, KIND_HOOKS, PROJECT_NAME, PluginSpec
from harness.provenance import Provenance, default_code, source_hash

KINDS: tuple[str, ...] = tuple(KIND_HOOKS)
_SINGULAR = {"detectors": "detector", "envs": "environment", "policies": "policy", "report_sections": "report section"}


@dataclass
class RegistryEntry:
    """One id of one kind, with where it came from and whether it can be made.

    ``distribution`` is the installed package (name, version) whose entry point registered it; None for a
    plugin registered at run time with :meth:`Registry.register`.
    """

    kind: str
    spec: PluginSpec
    source: str
    conflicts: list[str] = field(default_factory=list)
    error: str | None = None
    distribution: tuple[str, str] | None = None

    @property
    def id(self) -> str:
        return self.spec.id

    def missing_dependencies(self) -> list[str]:
        """Declared dependencies that are not importable (checked without importing them)."""
        return [name for name in self.spec.dependencies if _find_spec(name) is None]

    @property
    def status(self) -> str:
        """``ok``, ``conflict``, ``missing: pkg, ...`` or ``broken``."""
        if self.conflicts:
            return "conflict"
        if self.error:
            return "broken"
        missing = self.missing_dependencies()
        return f"missing: {', '.join(missing)}" if missing else "ok"

    def provenance(self) -> Provenance:
        """The distribution, version and source hash of the code behind this id (see :mod:`harness.provenance`)."""
        name, version = self.distribution or (None, None)
        return Provenance(name, version, source_hash(self.spec.code or default_code(self.spec.target)))


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin that could not be loaded or whose hook raised, with the error text."""

    source: str
    error: str
    kind: str | None = None


class Registry:
    """The three registries, loaded on first use from the ``failbench`` entry-point group."""

    def __init__(self, *, entry_point_group: str | None = ENTRY_POINT_GROUP) -> None:
        self._group = entry_point_group
        self._entries: dict[str, dict[str, RegistryEntry]] = {kind: {} for kind in KINDS}
        self._broken: list[BrokenPlugin] = []
        self._distributions: dict[str, tuple[str, str]] = {}
        self._loaded = False

    # -- loading ------------------------------------------------------------------------------
    def _ensure_loaded(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        manager = pluggy.PluginManager(PROJECT_NAME)
        manager.add_hookspecs(hookspecs)
        if self._group:
            for entry_point in importlib.metadata.entry_points(group=self._group):
                self._load_entry_point(manager, entry_point)
        for kind, hook_name in KIND_HOOKS.items():
            for impl in getattr(manager.hook, hook_name).get_hookimpls():
                self._collect(kind, impl.plugin_name, impl.function)

    def _load_entry_point(self, manager: pluggy.PluginManager, entry_point: importlib.metadata.EntryPoint) -> None:
        source = _describe_entry_point(entry_point)
        dist = getattr(entry_point, "dist", None)
        if dist is not None:
            self._distributions[source] = (dist.name, dist.version)
        try:
            plugin = entry_point.load()
            manager.register(plugin, name=source)
        except Exception as error:  # a broken plugin must not take the others down
            self._broken.append(BrokenPlugin(source, _error_text(error)))
            return
        try:
            manager.check_pending()
        except pluggy.PluginValidationError as error:
            manager.unregister(plugin)
            self._broken.append(BrokenPlugin(source, _error_text(error)))

    def _collect(self, kind: str, source: str, hook: Callable[[], Any]) -> None:
        try:
            specs = list(hook() or [])
            bad = [spec for spec in specs if not isinstance(spec, PluginSpec)]
            if bad:
                raise TypeError(f"hook returned {type(bad[0]).__name__}, expected PluginSpec")
        except Exception as error:
            self._broken.append(BrokenPlugin(source, _error_text(error), kind))
            return
        for spec in specs:
            self._add(kind, spec, source)

    def _add(self, kind: str, spec: PluginSpec, source: str) -> RegistryEntry:
        existing = self._entries[kind].get(spec.id)
        if existing is not None:
            existing.conflicts.append(source)
            return existing
        entry = RegistryEntry(kind, spec, source, distribution=self._distributions.get(source))
        self._entries[kind][spec.id] = entry
        return entry

    # -- programmatic registration ------------------------------------------------------------
    def register(self, kind: str, spec: PluginSpec, *, source: str = "harness.register()") -> None:
        """Add a plugin at run time, like ``gymnasium.register``; an id that exists is an error."""
        self._ensure_loaded()
        _check_kind(kind)
        existing = self._entries[kind].get(spec.id)
        if existing is not None:
            raise DuplicatePluginError(
                f"{_SINGULAR[kind]} id {spec.id!r} is registered twice: by {existing.source} and by {source}")
        self._add(kind, spec, source)

    # -- queries -------------------------------------------------------------------------------
    def entries(self, kind: str) -> list[RegistryEntry]:
        """Every entry of ``kind``, healthy or not, sorted by id."""
        self._ensure_loaded()
        _check_kind(kind)
        return sorted(self._entries[kind].values(), key=lambda entry: entry.id)

    def broken(self) -> list[BrokenPlugin]:
        """Plugins that failed to load or whose registration hook raised."""
        self._ensure_loaded()
        return list(self._broken)

    def ids(self, kind: str) -> list[str]:
        """The ids of ``kind`` that can be made (no conflict, no load error)."""
        return [entry.id for entry in self.entries(kind) if not entry.conflicts and not entry.error]

    def entry(self, kind: str, plugin_id: str) -> RegistryEntry:
        """The entry for ``plugin_id``; unknown or conflicting ids raise a helpful error."""
        self._ensure_loaded()
        _check_kind(kind)
        entry = self._entries[kind].get(plugin_id)
        if entry is None:
            known = sorted(self._entries[kind])
            close = difflib.get_close_matches(plugin_id, known, n=3)
            hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
            broken = f" {len(self._broken)} plugin(s) failed to load; see `failbench list`." if self._broken else ""
            raise UnknownPluginError(
                f"no {_SINGULAR[kind]} registered as {plugin_id!r}.{hint} Known: {known or 'none'}.{broken}")
        if entry.conflicts:
            sources = " and ".join([entry.source, *entry.conflicts])
            raise DuplicatePluginError(f"{_SINGULAR[kind]} id {plugin_id!r} is registered twice: by {sources}")
        return entry

    def resolve(self, kind: str, plugin_id: str) -> Callable[..., Any]:
        """Import and return the factory of ``plugin_id``."""
        entry = self.entry(kind, plugin_id)
        missing = entry.missing_dependencies()
        if missing:
            raise PluginUnavailableError(
                f"{_SINGULAR[kind]} {plugin_id!r} needs {', '.join(missing)}, which is not installed "
                f"(registered by {entry.source})")
        return _import_target(entry, entry.spec.target)

    def trainer(self, policy_id: str) -> Callable[..., Any]:
        """Import and return the function that trains policy ``policy_id`` (its spec's ``trainer``)."""
        entry = self.entry("policies", policy_id)
        if entry.spec.trainer is None:
            trainable = [e.id for e in self.entries("policies") if e.spec.trainer is not None]
            raise PluginUnavailableError(f"policy {policy_id!r} (registered by {entry.source}) declares no trainer; "
                                         f"policies that train here: {', '.join(trainable) or 'none'}")
        self.resolve("policies", policy_id)  # its dependencies, checked the same way
        return _import_target(entry, entry.spec.trainer)

    def make(self, kind: str, plugin_id: str, /, **params: Any) -> Any:
        """A ready instance of ``plugin_id``.

        Detectors and policies are built as ``factory(**defaults, **params)``.
        For an environment ``simulator:Task`` the factory builds an
        :class:`~harness.contracts.EnvPlugin` and its ``make(Task, seed=..., **options)``
        returns the ``gymnasium.Env``.
        """
        factory = self.resolve(kind, plugin_id)
        arguments = {**self.entry(kind, plugin_id).spec.defaults, **params}
        if kind != "envs":
            return factory(**arguments)
        task = plugin_id.split(":", 1)[1] if ":" in plugin_id else plugin_id
        seed = arguments.pop("seed", 0)
        return factory().make(task, seed=seed, **arguments)


def _import_target(entry: RegistryEntry, target: str | Callable[..., Any]) -> Callable[..., Any]:
    """``target`` itself, or the object a ``"module:attribute"`` string names; an import failure marks the
    entry broken and names it."""
    if not isinstance(target, str):
        return target
    module_name, _, attribute = target.partition(":")
    try:
        found: Any = importlib.import_module(module_name)
        for part in attribute.split("."):
            found = getattr(found, part)
    except Exception as error:
        entry.error = _error_text(error)
        raise PluginUnavailableError(
            f"{_SINGULAR[entry.kind]} {entry.id!r} failed to import {target} "
            f"(registered by {entry.source}): {entry.error}") from error
    return found


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"unknown registry kind {kind!r}; kinds are {list(KINDS)}")


def _find_spec(module_name: str) -> Any:
    try:
        return importlib.util.find_spec(module_name)
    except (ImportError, ValueError):
        return None


def _describe_entry_point(entry_point: importlib.metadata.EntryPoint) -> str:
    dist = getattr(entry_point, "dist", None)
    owner = f"{dist.name} {dist.version}" if dist is not None else "unknown distribution"
    return f"{owner} (entry point {entry_point.name!r} = {entry_point.value})"


def _error_text(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"


_default: Registry | None = None


def default_registry() -> Registry:
    """The process-wide registry behind ``harness.make_detector`` and friends."""
    global _default
    if _default is None:
        _default = Registry()
    return _default
