"""The run directory of ``failbench run``: its layout, and the one place its files are written and read.

Layout::

    RUN_DIR/matrix.json                 RunManifest: the validated matrix, its hash, versions, store
                                        fingerprints, and the plugin provenance per detector
    RUN_DIR/cells/<key>/result.json     CellResult: status, metrics per α (and native rules), sizes, timings,
                                        versions, provenance (the plugin's and failbench's code the key was
                                        made from)
    RUN_DIR/cells/<key>/scores.parquet  one row per test rollout (:data:`SCORES_COLUMNS`)
    RUN_DIR/summary.json                RunSummary: counts by status and the wall time of the last run
    RUN_DIR/cache/projections/<key>.pt  fitted projections that the run's cells share
                                        (:mod:`harness.info.projection_cache`; safe to delete)

The records and the cell result's schema are :mod:`harness.results`. Files are written atomically, so a file
that does not parse was damaged from outside; readers refuse it with a :class:`RunDirectoryError` naming the
file and how to recover, never a bare JSON traceback and never by skipping it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from harness.atomic import atomic_directory, atomic_write_text
from harness.errors import RunDirectoryError
from harness.results import CellResult, RunManifest, RunResult, RunSummary

__all__ = ["CELLS_DIR", "MATRIX_FILE", "PROJECTION_CACHE_DIR", "RESULT_FILE", "SCORES_COLUMNS", "SCORES_FILE", "SUMMARY_FILE",
           "RunDirectoryError", "cell_dir", "read_json", "read_manifest", "read_results", "read_run", "scores_path",
           "write_cell", "write_manifest", "write_summary"]

MATRIX_FILE = "matrix.json"
SUMMARY_FILE = "summary.json"
CELLS_DIR = "cells"
PROJECTION_CACHE_DIR = "cache/projections"
RESULT_FILE = "result.json"
SCORES_FILE = "scores.parquet"

#: The columns of a cell's ``scores.parquet``, one row per test rollout: its id and label, the per-step score
#: curve, its length and the steps the metrics read (after the cut to the task's shortest episode), the
#: injected mode and onset, the first alarm at the first calibrated α under the headline rule, and for
#: detectors that declare them the diagnosed mode and the normalised signals (T, m).
SCORES_COLUMNS = {"episode_id": pa.string(), "label": pa.int8(), "scores": pa.list_(pa.float64()),
                  "length": pa.int32(), "scored_length": pa.int32(), "failure_mode": pa.string(),
                  "failure_onset": pa.int32(), "alarm_step": pa.int32(), "diagnosed_mode": pa.string(),
                  "signals": pa.list_(pa.list_(pa.float32()))}


def cell_dir(run_dir: str | os.PathLike[str], key: str) -> Path:
    """The folder of the cell with content key ``key``."""
    return Path(run_dir) / CELLS_DIR / key


def scores_path(run_dir: str | os.PathLike[str], key: str) -> Path:
    """A cell's per-rollout test scores."""
    return cell_dir(run_dir, key) / SCORES_FILE


def write_cell(run_dir: str | os.PathLike[str], result: CellResult, columns: dict[str, list[Any]]) -> None:
    """A cell's folder, atomically: its ``result.json`` and, when it scored, its ``scores.parquet``."""
    with atomic_directory(cell_dir(run_dir, result.cell)) as staging:
        (staging / RESULT_FILE).write_text(json.dumps(result.to_json(), indent=1, default=float))
        if columns:
            pq.write_table(_scores_table(columns), staging / SCORES_FILE)


def _scores_table(columns: dict[str, list[Any]]) -> pa.Table:
    values = {**columns, "scores": [np.asarray(curve, dtype=np.float64).tolist() for curve in columns["scores"]],
              "signals": [None if s is None else np.asarray(s, dtype=np.float32).tolist() for s in columns["signals"]]}
    return pa.table({name: pa.array(values[name], kind) for name, kind in SCORES_COLUMNS.items()})


def write_manifest(run_dir: str | os.PathLike[str], manifest: RunManifest) -> None:
    _write_json(Path(run_dir) / MATRIX_FILE, manifest.to_json())


def write_summary(run_dir: str | os.PathLike[str], summary: RunSummary) -> None:
    _write_json(Path(run_dir) / SUMMARY_FILE, summary.to_json())


def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=1, default=str))


def read_json(path: Path) -> Any:
    """A run file's JSON; an empty, truncated or non-JSON file raises :class:`RunDirectoryError` naming it."""
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        hint = (f"delete {path.parent} to run that cell again" if path.name == RESULT_FILE
                else "rerun `failbench run` with the same matrix to rewrite it")
        raise RunDirectoryError(f"{path}: unreadable run file ({error}); {hint}") from None


def read_results(run_dir: str | os.PathLike[str]) -> list[CellResult]:
    """Every cell result in the run directory, in key order, each checked against the schema."""
    return [CellResult.from_json(read_json(path), path)
            for path in sorted(Path(run_dir).glob(f"{CELLS_DIR}/*/{RESULT_FILE}"))]


def read_manifest(run_dir: str | os.PathLike[str]) -> RunManifest:
    """The run's ``matrix.json``; a folder without one is not a run directory."""
    path = Path(run_dir) / MATRIX_FILE
    if not path.exists():
        raise RunDirectoryError(f"{run_dir}: no {MATRIX_FILE}; is this the --out folder of `failbench run`?")
    return RunManifest.from_json(read_json(path), path)


def read_run(run_dir: str | os.PathLike[str]) -> RunResult:
    """The whole run directory: its manifest and every cell result, whatever its status."""
    return RunResult(Path(run_dir), read_manifest(run_dir), read_results(run_dir))
