"""The run directory of ``failbench run``: its layout, written and read through this one module.

Layout::

    RUN_DIR/matrix.json                 the validated matrix, its hash, versions, store fingerprints, and
                                        the plugin provenance (distribution, version, code hash) per detector
    RUN_DIR/cells/<key>/result.json     status, metrics per α (and native rules), sizes, timings, versions,
                                        provenance (the plugin's and failbench's code the key was made from)
    RUN_DIR/cells/<key>/scores.parquet  episode_id, label, per-step test scores
    RUN_DIR/summary.json                counts by status and the wall time of the last run

The runner writes these files atomically, so a file that does not parse was damaged from outside; readers
refuse it with a :class:`RunDirectoryError` naming the file and how to recover, never a bare JSON traceback
and never by skipping it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from harness.errors import FailbenchError

MATRIX_FILE = "matrix.json"
SUMMARY_FILE = "summary.json"
CELLS_DIR = "cells"
RESULT_FILE = "result.json"
SCORES_FILE = "scores.parquet"


class RunDirectoryError(FailbenchError, ValueError):
    """A folder that is not a finished or partial ``failbench run`` directory, or a damaged file in one."""


def cell_dir(run_dir: str | os.PathLike[str], key: str) -> Path:
    """The folder of the cell with content key ``key``."""
    return Path(run_dir) / CELLS_DIR / key


def scores_path(run_dir: str | os.PathLike[str], key: str) -> Path:
    """A cell's per-rollout test scores."""
    return cell_dir(run_dir, key) / SCORES_FILE


def read_json(path: Path) -> Any:
    """A run file's JSON; an empty, truncated or non-JSON file raises :class:`RunDirectoryError` naming it."""
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        hint = (f"delete {path.parent} to run that cell again" if path.name == RESULT_FILE
                else "rerun `failbench run` with the same matrix to rewrite it")
        raise RunDirectoryError(f"{path}: unreadable run file ({error}); {hint}") from None


def read_results(run_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every cell result in the run directory, in key order."""
    return [read_json(path) for path in sorted(Path(run_dir).glob(f"{CELLS_DIR}/*/{RESULT_FILE}"))]


def read_manifest(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's ``matrix.json``; a folder without one is not a run directory."""
    path = Path(run_dir) / MATRIX_FILE
    if not path.exists():
        raise RunDirectoryError(f"{run_dir}: no {MATRIX_FILE}; is this the --out folder of `failbench run`?")
    return read_json(path)
