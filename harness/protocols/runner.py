"""Running a protocol matrix into a run directory: resumable, in local worker processes or on Ray.

The run directory's layout, and its readers, are :mod:`harness.rundir`.

A cell's key hashes its configuration, the fingerprint of its store's
episodes and the provenance of the code that computes it (the detector
plugin's distribution, version and source hash, and failbench's core source
hash: :mod:`harness.provenance`), so rerunning skips cells that finished
(``ok`` or ``n/a``) and reruns cells that errored, whose episodes changed or
whose code changed; ``rerun`` names detectors to rerun anyway. A run folder
holds one result per (protocol, detector label, seed): once a cell is
written, an older cell of the same slot (another configuration, episodes or
code) is removed, so no report mixes results of old code with new. Each cell directory is
written atomically by the driver (workers return their outcome), so an
interrupted run leaves whole cells only and a Ray worker on another machine
needs read access to the stores but no write access to RUN_DIR.

Executors: ``local`` runs cells in this process (``workers=1``) or in a pool
of spawned processes; ``ray`` submits each cell as a Ray task to the cluster at
``address`` (or the one already initialised, or a new local one), keeping at
most ``workers`` in flight. Every cell runs with one torch thread, so a
cell's numbers do not depend on where it ran.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Collection, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from harness.atomic import atomic_directory, atomic_write_text
from harness.data import RolloutStore
from harness.errors import ConfigurationError
from harness.protocols.cells import FINISHED, CellOutcome, run_cell, versions
from harness.protocols.matrix import Cell, Matrix, MatrixError, expand
from harness.provenance import CORE_CODE, source_hash
from harness.registry import default_registry
from harness.rundir import (CELLS_DIR, MATRIX_FILE, RESULT_FILE, SCORES_FILE, SUMMARY_FILE, cell_dir,
                            read_results)

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class Task:
    """A cell with where to find its episodes and where to write it: what a worker needs."""

    cell: Cell
    key: str
    store: Path
    out: Path
    provenance: dict[str, Any]
    superseded: tuple[str, ...] = ()


@dataclass(frozen=True)
class RunSummary:
    total: int
    skipped: int
    counts: dict[str, int]
    wall_s: float

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total, "skipped": self.skipped, "counts": self.counts, "wall_s": self.wall_s}


def store_fingerprint(store: RolloutStore) -> str:
    """A hash of the store's episode headers: it changes when episodes are added, removed or rewritten."""
    text = json.dumps(sorted((info.to_json() for info in store.infos()), key=lambda i: i["episode_id"]),
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def execute_task(task: Task) -> CellOutcome:
    """Run one cell on its store's episodes with one torch thread (in whichever process executes it)."""
    with _one_torch_thread():
        return run_cell(task.cell, RolloutStore(task.store).read(), task.key, task.provenance)


@contextmanager
def _one_torch_thread() -> Iterator[None]:
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def write_cell(directory: Path, outcome: CellOutcome) -> None:
    with atomic_directory(directory) as staging:
        (staging / RESULT_FILE).write_text(json.dumps(outcome.result, indent=1, default=float))
        if outcome.columns:
            pq.write_table(_scores_table(outcome.columns), staging / SCORES_FILE)


_COLUMN_TYPES = {"episode_id": pa.string(), "label": pa.int8(), "scores": pa.list_(pa.float64()),
                 "length": pa.int32(), "scored_length": pa.int32(), "failure_mode": pa.string(),
                 "failure_onset": pa.int32(), "alarm_step": pa.int32(), "diagnosed_mode": pa.string(),
                 "signals": pa.list_(pa.list_(pa.float32()))}


def _scores_table(columns: dict[str, list[Any]]) -> pa.Table:
    values = {**columns, "scores": [np.asarray(curve, dtype=np.float64).tolist() for curve in columns["scores"]],
              "signals": [None if s is None else np.asarray(s, dtype=np.float32).tolist() for s in columns["signals"]]}
    return pa.table({name: pa.array(values[name], kind) for name, kind in _COLUMN_TYPES.items()})


def plan(matrix: Matrix, out: Path, rerun: Collection[str] = ()) -> tuple[list[Task], int]:
    """The tasks still to run, and how many cells already finished.

    ``rerun`` names detectors (ids or labels) whose finished cells run again; ``"all"`` reruns every cell.
    """
    _check_rerun(matrix, rerun)
    fingerprints = {name: store_fingerprint(RolloutStore(matrix.store_path(name))) for name in matrix.stores}
    provenance = _provenance(matrix)
    existing = {result["cell"]: result for result in read_results(out)}
    by_slot = _keys_by_slot(existing.values())
    rerun = set(rerun)
    tasks, done = [], 0
    for cell in expand(matrix):
        key = cell.key(fingerprints[cell.protocol.store], provenance[cell.detector_id])
        superseded = tuple(k for k in by_slot.get(cell.slot, ()) if k != key)
        previous = existing.get(key)
        chosen = bool({"all", cell.detector_id, cell.detector_label} & rerun)
        if previous is not None and previous["status"] in FINISHED and not chosen:
            done += 1
            _remove_cells(out, superseded)
            continue
        tasks.append(Task(cell, key, matrix.store_path(cell.protocol.store), out, provenance[cell.detector_id],
                          superseded))
    _write_json(out / MATRIX_FILE, {"matrix": matrix.model_dump(mode="json"), "hash": matrix.config_hash(),
                                      "stores": fingerprints, "versions": versions(),
                                      "provenance": {detector: p["plugin"] for detector, p in provenance.items()}})
    return tasks, done


def _check_rerun(matrix: Matrix, rerun: Collection[str]) -> None:
    known = {"all"} | {d.id for d in matrix.detectors} | {label for d in matrix.detectors for label, _ in d.variants()}
    unknown = sorted(set(rerun) - known)
    if unknown:
        raise MatrixError(f"rerun names {unknown}, which the matrix does not run; its detectors: "
                         f"{sorted(known - {'all'})} (or 'all')")


def _provenance(matrix: Matrix) -> dict[str, dict[str, Any]]:
    """Per detector id of the matrix, the code its cells are keyed by: the plugin's and failbench's core."""
    core = source_hash(CORE_CODE)
    registry = default_registry()
    return {d.id: {"plugin": registry.entry("detectors", d.id).provenance().as_dict(), "core": core}
            for d in matrix.detectors}


def _keys_by_slot(results: Iterable[dict[str, Any]]) -> dict[tuple[str, str, int], list[str]]:
    """The keys of cells already in the run folder, by (protocol, detector label, seed)."""
    slots: dict[tuple[str, str, int], list[str]] = {}
    for result in results:
        slots.setdefault((result["protocol"], result["detector"], result["seed"]), []).append(result["cell"])
    return slots


def _remove_cells(out: Path, keys: Iterable[str]) -> None:
    for key in keys:
        shutil.rmtree(cell_dir(out, key), ignore_errors=True)


def run_matrix(matrix: Matrix, out: str | os.PathLike[str], *, executor: str = "local", workers: int = 1,
               address: str | None = None, rerun: Collection[str] = (),
               progress: Callable[[int, int, dict[str, Any]], None] | None = None) -> RunSummary:
    """Run every unfinished cell of ``matrix`` into ``out``; ``progress(done, total, result)`` after each cell.

    ``rerun`` names detectors (ids or labels, or ``"all"``) whose finished cells run again.

    ``address`` is the Ray cluster for ``executor="ray"`` (``"auto"``, ``"ray://host:10001"``; ``None``: the
    cluster this process already joined, else a new local one).
    """
    if executor not in EXECUTORS:
        raise ConfigurationError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if workers < 1:
        raise ConfigurationError(f"workers must be at least 1, got {workers}")
    if address is not None and executor != "ray":
        raise ConfigurationError(f"address is for the ray executor; the {executor} executor takes none")
    out = Path(out)
    (out / CELLS_DIR).mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    tasks, done = plan(matrix, out, rerun)
    counts: dict[str, int] = {}
    outcomes = _ray_outcomes(tasks, workers, address) if executor == "ray" else _local_outcomes(tasks, workers)
    for index, (task, outcome) in enumerate(outcomes, start=1):
        write_cell(cell_dir(out, task.key), outcome)
        _remove_cells(out, task.superseded)
        status = outcome.result["status"]
        counts[status] = counts.get(status, 0) + 1
        if progress is not None:
            progress(index, len(tasks), outcome.result)
    summary = RunSummary(total=len(tasks) + done, skipped=done, counts=counts, wall_s=time.perf_counter() - started)
    _write_json(out / SUMMARY_FILE, summary.as_dict())
    return summary


def _local_outcomes(tasks: list[Task], workers: int) -> Iterable[tuple[Task, CellOutcome]]:
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            yield task, execute_task(task)
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=exit_with_parent,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(execute_task, task): task for task in tasks}
        for future in as_completed(futures):
            yield futures[future], future.result()


def exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Worker initializer: end this worker as soon as the runner that spawned it is gone (even after kill -9).

    Without it a killed runner leaves its workers computing cells nobody will write.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _ray_outcomes(tasks: list[Task], workers: int, address: str | None) -> Iterable[tuple[Task, CellOutcome]]:
    """Cells as Ray tasks (one CPU each), at most ``workers`` in flight, yielded as they finish."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(execute_task)
    queue, running = list(reversed(tasks)), {}
    while queue or running:
        while queue and len(running) < workers:
            task = queue.pop()
            running[remote.remote(task)] = task
        finished, _ = ray.wait(list(running), num_returns=1)
        task = running.pop(finished[0])
        yield task, ray.get(finished[0])


def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=1, default=str))


def load_results(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every cell result in a run directory (see :func:`harness.rundir.read_results`)."""
    return read_results(out)
