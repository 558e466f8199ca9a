"""What made a result: a plugin's distribution, version and a hash of the code its numbers depend on.

A cell of a protocol matrix is keyed by its configuration, its episodes and this provenance, so that a new
version of a plugin, or edited code under the same version, never reuses the cells of the old one (the
stale-results bug: a rerun after upgrading a detector kept the old scores). The code hashed for a plugin is
what its :class:`~harness.plugins.PluginSpec` declares in ``code`` (default: the package of its ``target``),
and :data:`CORE_CODE` is the part of failbench that turns a detector's scores into a cell's numbers.
"""

from __future__ import annotations

import hashlib
import importlib.util
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

#: The failbench modules a cell's numbers depend on besides the detector's own code: data loading, splits,
#: the detection pipeline, calibration and metrics. Reports, plots, the CLI and collection are not among them.
CORE_CODE: tuple[str, ...] = ("harness.contracts", "harness.data", "harness.detect", "harness.eval", "harness.info",
                              "harness.nets", "harness.protocols")


@dataclass(frozen=True)
class Provenance:
    """Where a registered plugin comes from: ``distribution`` and ``version`` (None when it was registered at
    run time rather than installed) and ``code``, a hash of its declared source files."""

    distribution: str | None
    version: str | None
    code: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        owner = f"{self.distribution} {self.version}" if self.distribution else "registered at run time"
        return f"{owner} (code {self.code})"


def source_hash(modules: Sequence[str]) -> str:
    """A hash of the Python source of ``modules``: a package counts with every ``.py`` file below it.

    Files are read by path relative to each module's root, so the hash does not depend on where the code is
    installed. A module that cannot be found raises :class:`ModuleNotFoundError` naming it.
    """
    digest = hashlib.sha256()
    for module in sorted(set(modules)):
        digest.update(module.encode())
        digest.update(_module_hash(module).encode())
    return digest.hexdigest()[:16]


def _module_hash(module: str) -> str:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None and not spec.submodule_search_locations:
        raise ModuleNotFoundError(f"cannot hash the source of {module!r}: no such module")
    if spec.submodule_search_locations:
        roots = [Path(location) for location in spec.submodule_search_locations]
        files = [(root, path) for root in roots for path in sorted(root.rglob("*.py"))]
    else:
        path = Path(spec.origin)
        files = [(path.parent, path)]
    digest = hashlib.sha256()
    for root, path in files:
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def target_module(target: Any) -> str:
    """The module a plugin's ``target`` lives in: the part before ``:``, or the object's ``__module__``."""
    return target.partition(":")[0] if isinstance(target, str) else target.__module__


def default_code(target: Any) -> tuple[str, ...]:
    """The code that keys a plugin that declares none: the package of its target module (the module itself
    when it is a top-level module)."""
    module = target_module(target)
    package = module.rpartition(".")[0]
    return (package or module,)
