"""Protocols and the protocol matrix: splits, TOML matrices, cells and the resumable runner.

* :class:`Protocol` (``in-domain``, ``cross-model``, ``sim-to-real``, ``cross-task``, ``cross-embodiment``;
  :data:`~harness.protocols.splits.KINDS`) splits stored rollouts.
* :func:`load_matrix` validates a matrix TOML file; :func:`expand` lists its cells.
* :func:`run_matrix` runs the unfinished cells into a run directory (``local`` or ``ray`` executor);
  :func:`load_results` reads them back.
"""

import importlib
from typing import Any

_EXPORTS = {
    "KINDS": "splits", "Protocol": "splits", "Split": "splits",
    "Cell": "matrix", "Matrix": "matrix", "MatrixError": "matrix", "expand": "matrix", "load_matrix": "matrix",
    "CellOutcome": "cells", "run_cell": "cells",
    "EXECUTORS": "runner", "RunSummary": "runner", "load_results": "runner", "run_matrix": "runner",
    "store_fingerprint": "runner",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'harness.protocols' has no attribute {name!r}")
    return getattr(importlib.import_module(f"harness.protocols.{_EXPORTS[name]}"), name)
