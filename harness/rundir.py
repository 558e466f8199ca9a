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

**The cell result** (``result.json``, schema version :data:`RESULT_SCHEMA_VERSION`): :data:`RESULT_FIELDS`
names every key, what it holds and for which :class:`Status` it is present; :func:`read_results` checks each
file against it (a missing key, an unknown status, a newer schema version are errors naming the file), so
leaderboard tooling and notebooks can code against these keys.
"""

from __future__ import annotations

import json
import os
from enum import StrEnum
from pathlib import Path
from typing import Any

from harness.errors import FailbenchError

MATRIX_FILE = "matrix.json"
SUMMARY_FILE = "summary.json"
CELLS_DIR = "cells"
RESULT_FILE = "result.json"
SCORES_FILE = "scores.parquet"


RESULT_SCHEMA_VERSION = 1


class RunDirectoryError(FailbenchError, ValueError):
    """A folder that is not a finished or partial ``failbench run`` directory, or a damaged file in one."""


class Status(StrEnum):
    """A cell's outcome: metrics computed, the detector does not apply (the reason says why), or a failure
    (kept with its traceback and retried by the next run)."""

    OK = "ok"
    NOT_APPLICABLE = "n/a"
    ERROR = "error"


_ALL, _OK, _NOT_OK = frozenset(Status), frozenset({Status.OK}), frozenset({Status.NOT_APPLICABLE, Status.ERROR})
#: Every key of a cell's ``result.json``: (what it holds, the statuses whose results always carry it). Keys with
#: no status are optional (present where they apply).
RESULT_FIELDS: dict[str, tuple[str, frozenset[Status]]] = {
    "schema_version": ("this layout's version (RESULT_SCHEMA_VERSION)", _ALL),
    "cell": ("the content key: configuration, episodes and code", _ALL),
    "status": ("ok, n/a or error (Status)", _ALL),
    "protocol": ("the protocol's name in the matrix", _ALL),
    "protocol_label": ("the protocol's name with its kind, as tables show it", _ALL),
    "kind": ("the protocol kind (harness.protocols.splits.KINDS)", _ALL),
    "ood": ("whether the protocol is out of distribution (every kind but in-domain)", _ALL),
    "detector": ("the detector's label (its id, plus swept values)", _ALL),
    "detector_id": ("the registered detector id", _ALL),
    "params": ("the parameters the matrix set, with the plugin's ood_params filled in", _ALL),
    "seed": ("the split and fit seed", _ALL),
    "alphas": ("the matrix's α", _ALL),
    "versions": ("failbench, python, numpy, torch, scikit-learn and numba versions", _ALL),
    "provenance": ("the plugin's distribution, version and code hash, and failbench's core code hash", _ALL),
    "floor": ("the id of the detector's declared sanity floor, or null", _ALL),
    "floor_match": ("the parameters a floor cell must share with this one", frozenset()),
    "summary": ("the plugin's one-line summary", _ALL),
    "reason": ("why the cell is n/a, or the error", _NOT_OK),
    "stage": ("the stage that raised (harness.protocols.cells.STAGES)", _NOT_OK),
    "traceback": ("the error's traceback", frozenset({Status.ERROR})),
    "sizes": ("train, calibration and test sizes, their successes, successes moved to calibration", _OK),
    "resolved_params": ("every parameter of the built detector", _OK),
    "timings": ("fit_s, score_s, score_per_step_us, monitor_step_us (null without a streaming monitor)", _OK),
    "fit_notes": ("facts about the fit the detector reports", _OK),
    "first_scored_step": ("the earliest step with a score on the test set (NaN before it)", _OK),
    "metrics": ("per α: AUC (max-pooled, per-step), TPR, TNR, BA, BA versus progress, calibration check, ... "
                "under the band rule", _OK),
    "metrics_pointwise": ("the same under the paper's pointwise rule", _OK),
    "alphas_na": ("α the calibration successes cannot support under the band rule, with why", _OK),
    "alphas_na_pointwise": ("the same under the pointwise rule", _OK),
    "thresholds": ("per α, the band rule's fitted threshold", _OK),
    "signal_cache": ("hits and misses in the windowed-signal cache", _OK),
    "native": ("per α, metrics under the detector's native alarm rule", frozenset()),
    "native_alphas_na": ("α the native rule cannot calibrate, with why", frozenset()),
    "signal_names": ("the detector's per-step signals, for those that declare signals", frozenset()),
}


def check_result(result: Any, path: Path) -> dict[str, Any]:
    """``result`` if it follows the schema; else :class:`RunDirectoryError` naming the file and the key.

    A result written before the schema was versioned counts as version 1; one of a newer version than this
    failbench reads is refused.
    """
    if not isinstance(result, dict):
        raise RunDirectoryError(f"{path}: a cell result must be a JSON object, got {type(result).__name__}")
    version = result.get("schema_version", 1)
    if not isinstance(version, int) or version > RESULT_SCHEMA_VERSION:
        raise RunDirectoryError(f"{path}: result schema version {version!r} is newer than this failbench reads "
                                f"({RESULT_SCHEMA_VERSION}); upgrade failbench")
    try:
        status = Status(result.get("status"))
    except ValueError:
        raise RunDirectoryError(f"{path}: status {result.get('status')!r} is none of "
                                f"{[s.value for s in Status]}") from None
    missing = [key for key, (_, statuses) in RESULT_FIELDS.items()
               if status in statuses and key not in result and key != "schema_version"]
    if missing:
        raise RunDirectoryError(f"{path}: a cell result with status {status.value!r} lacks {missing}; delete "
                                f"{path.parent} to run that cell again")
    return result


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
    """Every cell result in the run directory, in key order, each checked against :data:`RESULT_FIELDS`."""
    return [check_result(read_json(path), path)
            for path in sorted(Path(run_dir).glob(f"{CELLS_DIR}/*/{RESULT_FILE}"))]


def read_manifest(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's ``matrix.json``; a folder without one is not a run directory."""
    path = Path(run_dir) / MATRIX_FILE
    if not path.exists():
        raise RunDirectoryError(f"{run_dir}: no {MATRIX_FILE}; is this the --out folder of `failbench run`?")
    return read_json(path)
