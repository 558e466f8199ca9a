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
most ``workers`` in flight, through the Ray loop ``collect`` uses too
(:mod:`harness.ray_loop`): a cell that runs past ``cell_timeout_s`` is
cancelled and one whose worker dies is recorded, as an ``error`` whose stage
is ``timeout`` or ``crash``, and the other cells go on. Every cell runs with
one torch thread, so a cell's numbers do not depend on where it ran; with the
local executor it fits independent models (a detector's per-signal GRUs) on its
share of the cores, which changes no number. The cells of a run share their fitted projections
(``RUN_DIR/cache/projections``, :mod:`harness.info.projection_cache`): a projection that one cell fitted on
the same rollouts with the same parameters and seed is loaded, not fitted again, which changes no number.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Collection, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from harness.data import RolloutStore
from harness.errors import ConfigurationError
from harness.protocols.cells import CellOutcome, new_result, run_cell, versions
from harness.protocols.matrix import Cell, Matrix, MatrixError, expand
from harness.provenance import CORE_CODE, source_hash
from harness.ray_loop import TaskFailure, ray_imap
from harness.registry import default_registry
from harness.results import CellResult, RunManifest, RunSummary
from harness.rundir import (
    CELLS_DIR,
    PROJECTION_CACHE_DIR,
    cell_dir,
    read_results,
    write_cell,
    write_manifest,
    write_summary,
)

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
    fit_threads: int = 1


def store_fingerprint(store: RolloutStore) -> str:
    """A hash of the store's episode headers: it changes when episodes are added, removed or rewritten."""
    text = json.dumps(sorted((info.to_json() for info in store.infos()), key=lambda i: i["episode_id"]),
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def execute_task(task: Task) -> CellOutcome:
    """Run one cell on its store's episodes with one torch thread (in whichever process executes it), and
    ``task.fit_threads`` threads for fitting independent models (a detector's per-signal GRUs; see
    :func:`harness.detect.gru.independent_fit_threads`: the results do not depend on it), sharing fitted
    projections with the run's other cells (``RUN_DIR/cache/projections``)."""
    from harness.detect.gru import independent_fit_threads
    from harness.info.projection_cache import projection_cache

    with (_one_torch_thread(), independent_fit_threads(task.fit_threads),
          projection_cache(task.out / PROJECTION_CACHE_DIR)):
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


def plan(matrix: Matrix, out: Path, rerun: Collection[str] = ()) -> tuple[list[Task], int]:
    """The tasks still to run, in the order :func:`spread_by_split` gives them, and how many cells already
    finished.

    ``rerun`` names detectors (ids or labels) whose finished cells run again; ``"all"`` reruns every cell.
    """
    _check_rerun(matrix, rerun)
    fingerprints = {name: store_fingerprint(RolloutStore(matrix.store_path(name))) for name in matrix.stores}
    provenance = _provenance(matrix)
    existing = {result.cell: result for result in read_results(out)}
    by_slot = _keys_by_slot(existing.values())
    rerun = set(rerun)
    tasks, done = [], 0
    for cell in expand(matrix):
        key = cell.key(fingerprints[cell.protocol.store], provenance[cell.detector_id])
        superseded = tuple(k for k in by_slot.get(cell.slot, ()) if k != key)
        previous = existing.get(key)
        chosen = bool({"all", cell.detector_id, cell.detector_label} & rerun)
        if previous is not None and previous.finished and not chosen:
            done += 1
            _remove_cells(out, superseded)
            continue
        tasks.append(Task(cell, key, matrix.store_path(cell.protocol.store), out, provenance[cell.detector_id],
                          superseded))
    write_manifest(out, RunManifest(matrix.model_dump(mode="json"), matrix.config_hash(), fingerprints, versions(),
                                    {detector: p["plugin"] for detector, p in provenance.items()}))
    return spread_by_split(tasks), done


def spread_by_split(tasks: list[Task]) -> list[Task]:
    """``tasks`` round-robin over their (protocol, seed) groups, each group in matrix order.

    The cells of one group train on the same split, so they fit the same projections: a detector, its summary
    floor, its ablation rows, and their out-of-distribution refits. Next to each other they start together on
    two workers and both fit what neither has stored yet; spread apart, the later ones load it from the run's
    projection cache. The order changes no number.
    """
    groups: dict[tuple[str, int], list[Task]] = {}
    for task in tasks:
        groups.setdefault((task.cell.protocol.name, task.cell.seed), []).append(task)
    return [task for turn in itertools.zip_longest(*groups.values()) for task in turn if task is not None]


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


def _keys_by_slot(results: Iterable[CellResult]) -> dict[tuple[str, str, int], list[str]]:
    """The keys of cells already in the run folder, by (protocol, detector label, seed)."""
    slots: dict[tuple[str, str, int], list[str]] = {}
    for result in results:
        slots.setdefault(result.slot, []).append(result.cell)
    return slots


def _remove_cells(out: Path, keys: Iterable[str]) -> None:
    for key in keys:
        shutil.rmtree(cell_dir(out, key), ignore_errors=True)


def run_matrix(matrix: Matrix, out: str | os.PathLike[str], *, executor: str = "local", workers: int = 1,
               address: str | None = None, rerun: Collection[str] = (), cell_timeout_s: float | None = None,
               progress: Callable[[int, int, CellResult], None] | None = None) -> RunSummary:
    """Run every unfinished cell of ``matrix`` into ``out``; ``progress(done, total, result)`` after each cell.

    ``rerun`` names detectors (ids or labels, or ``"all"``) whose finished cells run again.

    ``address`` is the Ray cluster for ``executor="ray"`` (``"auto"``, ``"ray://host:10001"``; ``None``: the
    cluster this process already joined, else a new local one). ``cell_timeout_s`` (ray only; default none)
    cancels a cell that runs longer and records it as an error.
    """
    if executor not in EXECUTORS:
        raise ConfigurationError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if workers < 1:
        raise ConfigurationError(f"workers must be at least 1, got {workers}")
    if address is not None and executor != "ray":
        raise ConfigurationError(f"address is for the ray executor; the {executor} executor takes none")
    if cell_timeout_s is not None and (executor != "ray" or cell_timeout_s <= 0):
        raise ConfigurationError(f"a cell timeout is a positive number of seconds for the ray executor, got "
                                 f"{cell_timeout_s} with the {executor} executor")
    out = Path(out)
    (out / CELLS_DIR).mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    tasks, done = plan(matrix, out, rerun)
    counts: dict[str, int] = {}
    outcomes = (_ray_outcomes(tasks, workers, address, cell_timeout_s) if executor == "ray"
                else _local_outcomes(tasks, workers))
    for index, (task, outcome) in enumerate(outcomes, start=1):
        write_cell(out, outcome.result, outcome.columns)
        _remove_cells(out, task.superseded)
        status = outcome.result.status.value
        counts[status] = counts.get(status, 0) + 1
        if progress is not None:
            progress(index, len(tasks), outcome.result)
    summary = RunSummary(total=len(tasks) + done, skipped=done, counts=counts, wall_s=time.perf_counter() - started)
    write_summary(out, summary)
    return summary


def _local_outcomes(tasks: list[Task], workers: int) -> Iterable[tuple[Task, CellOutcome]]:
    """Cells in this process (one worker) or a pool; each gets its share of this machine's cores for fitting
    independent models (Ray tasks reserve one CPU each and keep one)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    tasks = [replace(task, fit_threads=max(1, cores // workers)) for task in tasks]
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


def _ray_outcomes(tasks: list[Task], workers: int, address: str | None, timeout_s: float | None
                  ) -> Iterable[tuple[Task, CellOutcome]]:
    """Cells as Ray tasks (one CPU each), at most ``workers`` in flight, yielded as they finish; a cell the
    loop lost (timed out, worker died) is an error result of that cell."""
    for index, outcome in ray_imap(execute_task, tasks, workers=workers, timeout_s=timeout_s, address=address):
        task = tasks[index]
        yield task, (lost_cell(task, outcome) if isinstance(outcome, TaskFailure) else outcome)


def lost_cell(task: Task, failure: TaskFailure) -> CellOutcome:
    """The error result of a cell whose Ray task gave no result; its stage is the failure's kind."""
    result = new_result(task.cell, task.key, task.provenance, task.cell.protocol.name)
    result.reason, result.stage, result.traceback = f"cell {failure.message}", failure.kind, failure.message
    return CellOutcome(result)


def load_results(out: str | os.PathLike[str]) -> list[CellResult]:
    """Every cell result in a run directory (see :func:`harness.rundir.read_results`)."""
    return read_results(out)
