"""Running one cell as a pipeline of named stages, the same for every detector: split, fit, score (once),
calibrate (once per rule), evaluate, diagnose, time (:data:`STAGES`).

A cell's outcome is ``ok`` (metrics computed), ``n/a`` (the detector does not
apply: a missing field, too few samples, other embedding dimensions; the
reason is kept) or ``error`` (anything else; the traceback is kept and the
cell is retried on the next run); both name the ``stage`` that raised. Scores are cut to each task's shortest
length before evaluation, so that episode length cannot leak the label.

``signal_cache`` counts the cell's lookups in the windowed-signal cache
(:func:`harness.info.signals.default_cache`): a rerun on the same episodes
with the same projection, window, k and metrics computes no signal again.

Out-of-distribution protocols give the detector the parameters its plugin
declares for them (``PluginSpec.ood_params``) where the matrix leaves them
unset.

**Alarms.** The headline rule is the band variant of functional CP
(``metrics``), which bounds the chance that a success alarms anywhere by α;
the paper's pointwise rule is kept beside it (``metrics_pointwise``). Each
α's metrics carry a calibration check: the TNR on test successes with its
exact binomial 95% interval. The split tops calibration up with training
successes so that the smallest α of the matrix can be calibrated (see
:mod:`harness.protocols.splits`).

**No opinion.** NaN scores never alarm and never enter pooling or
calibration; the cell records the detector's ``first_scored_step`` on the
test set, and ``unscored`` test rollouts (no scored step) per α.
"""

from __future__ import annotations

import platform
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.contracts import Capabilities, NativelyCalibrated, capabilities_of, step_records
from harness.data import NotApplicableError, Rollout, RolloutSet
from harness.detect.conformal import METHODS, CalibrationSizeError, FunctionalCP, minimum_size, progress_of
from harness.eval import alarm_stats, balanced_accuracy_vs_progress, evaluate, first_scored_step, task_min_lengths
from harness.eval.metrics import PROGRESS_POINTS, truncate_to_task_min_length
from harness.info.signals import default_cache
from harness.protocols.matrix import Cell
from harness.protocols.splits import Split
from harness.results import CellResult, Status

#: The headline alarm rule, and the result key of each rule's per-α metrics.
HEADLINE_METHOD = "band"
METRICS_KEY = {"band": "metrics", "pointwise": "metrics_pointwise"}


@dataclass
class CellOutcome:
    """What a cell produced: its result and, when it ran, one row per test rollout
    (:data:`harness.rundir.SCORES_COLUMNS`).

    ``columns`` holds, per test rollout: ``episode_id``, ``label``, ``scores`` (the
    per-step score curve), ``length`` and ``scored_length`` (the steps the
    metrics read, after the cut to the task's shortest episode), the injected
    ``failure_mode`` and ``failure_onset`` (or None), the harness's first
    ``alarm_step`` at the first calibrated α under the headline rule (or None), for detectors that diagnose the
    ``diagnosed_mode``, and for GRU-pipeline detectors the normalised
    ``signals`` (T, m) that fed the GRUs.
    """

    result: CellResult
    columns: dict[str, list[Any]] = field(default_factory=dict)


def detector_params(cell: Cell) -> dict[str, Any]:
    """The cell's detector parameters; under an out-of-distribution protocol, the plugin's declared
    ``ood_params`` fill those the matrix leaves unset."""
    params = dict(cell.params)
    if cell.protocol.protocol().ood:
        params = {**_spec(cell).ood_params, **params}
    return params


def versions() -> dict[str, str]:
    """Versions of the packages a result depends on."""
    import importlib.metadata as metadata

    import harness

    out = {"failbench": harness.__version__, "python": platform.python_version()}
    for package in ("numpy", "torch", "scikit-learn", "numba"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    return out


def run_cell(cell: Cell, rollouts: RolloutSet, key: str, provenance: dict[str, Any] | None = None) -> CellOutcome:
    """Run ``cell`` on the stored ``rollouts`` (the protocol's store); never raises for a detector's failure.

    The cell passes through :data:`STAGES` in order; an ``n/a`` or ``error`` result names the ``stage`` that
    raised. ``provenance`` (the plugin's distribution, version and code hash, and failbench's core code hash,
    as the cell's key holds them) is recorded in the result, and an ok cell's ``timings`` hold its whole
    time in this process (``cell_s``: every stage, not reading the store) beside its fit and scoring.
    """
    started = time.perf_counter()
    result = new_result(cell, key, provenance, cell.protocol.protocol().label(rollouts))
    run = CellRun(cell, rollouts, result)
    cache = default_cache()
    lookups = (cache.hits, cache.misses)
    stage = STAGES[0][0]
    try:
        for stage, step in STAGES:
            step(run)
    except NotApplicableError as error:
        result.status, result.reason, result.stage = Status.NOT_APPLICABLE, str(error), stage
        return CellOutcome(result)
    except Exception as error:  # recorded, retried on the next run
        result.reason, result.stage = f"{type(error).__name__}: {error}", stage
        result.traceback = traceback.format_exc()
        return CellOutcome(result)
    result.signal_cache = {"hits": cache.hits - lookups[0], "misses": cache.misses - lookups[1]}
    result.timings["cell_s"] = time.perf_counter() - started
    result.status = Status.OK
    return CellOutcome(result, run.columns)


def new_result(cell: Cell, key: str, provenance: dict[str, Any] | None, protocol_label: str) -> CellResult:
    """The result header of ``cell`` (which cell, what made it), as an ``error`` with no reason yet: only a
    cell whose stages all pass becomes ``ok``, and one that fails is given its reason and stage."""
    protocol, spec = cell.protocol.protocol(), _spec(cell)
    return CellResult(cell=key, status=Status.ERROR, protocol=protocol.name, protocol_label=protocol_label,
                      kind=protocol.kind, ood=protocol.ood, detector=cell.detector_label,
                      detector_id=cell.detector_id, params=detector_params(cell), seed=cell.seed,
                      alphas=list(cell.alphas), versions=versions(), provenance=provenance or {}, floor=spec.floor,
                      summary=spec.summary, floor_match=list(spec.floor_match), reference=spec.reference)


@dataclass
class CellRun:
    """What a cell's stages hand on: each stage reads what the earlier ones set, and adds to ``result`` (the
    cell's result.json) and ``columns`` (its scores.parquet)."""

    cell: Cell
    rollouts: RolloutSet
    result: CellResult
    columns: dict[str, list[Any]] = field(default_factory=dict)
    split: Split | None = None
    detector: Any = None
    capabilities: Capabilities = field(default_factory=Capabilities)
    calibration: RolloutSet | None = None
    test_scores: list[np.ndarray] = field(default_factory=list)
    cut_calibration: list[np.ndarray] = field(default_factory=list)
    cut_test: list[np.ndarray] = field(default_factory=list)
    shortest: dict[str, int] = field(default_factory=dict)
    thresholds: dict[str, dict[float, FunctionalCP]] = field(default_factory=dict)


def split_stage(run: CellRun) -> None:
    """The protocol's train / calibration / test split at the cell's seed; a one-outcome test set is n/a."""
    cell = run.cell
    split = cell.protocol.protocol().split(run.rollouts, cell.seed,
                                           min_calibration_successes=minimum_size(min(cell.alphas), HEADLINE_METHOD))
    outcomes = set(split.test.labels().tolist())
    if len(outcomes) < 2:
        raise NotApplicableError(f"n/a: the test set holds only {'failures' if outcomes == {1} else 'successes'}"
                                 f" ({len(split.test)} episodes); AUC and balanced accuracy are undefined")
    run.result.sizes = {name: len(part) for name, part in
                        (("train", split.train), ("calibration", split.calibration), ("test", split.test))}
    run.result.sizes |= {"calibration_successes": len(split.calibration.successes()),
                            "test_successes": len(split.test.successes()),
                            "moved_to_calibration": split.moved_to_calibration}
    run.result.tasks = {name: sorted({info.task for info in part.infos}) for name, part in
                        (("train", split.train), ("calibration", split.calibration), ("test", split.test))}
    run.result.tasks["held_out"] = list(split.held_out_tasks)
    run.split, run.calibration = split, split.calibration.successes()


def fit_stage(run: CellRun) -> None:
    """Build the detector with the cell's parameters and fit it on the training set (timed), after checking
    that the set holds the outcomes its fit declares it needs."""
    from harness import make_detector

    started = time.perf_counter()
    run.detector = make_detector(run.cell.detector_id, **run.result.params)
    run.capabilities = capabilities_of(run.detector)
    run.result.resolved_params = run.detector.get_params()
    check_training_outcomes(run.split.train, run.capabilities.fit_outcomes, run.cell.detector_label)
    run.detector.fit(run.split.train, seed=run.cell.seed)
    run.result.timings = {"fit_s": time.perf_counter() - started}
    run.result.fit_notes = run.detector.fit_notes()


def score_stage(run: CellRun) -> None:
    """Score the calibration successes and the test set once (timed), and cut both to each task's shortest
    episode so that length cannot leak the label."""
    started = time.perf_counter()
    calibration_scores, run.test_scores = run.detector.score(run.calibration), run.detector.score(run.split.test)
    seconds = time.perf_counter() - started
    steps = int(run.calibration.lengths().sum() + run.split.test.lengths().sum())
    run.result.timings |= {"score_s": seconds, "score_per_step_us": seconds * 1e6 / max(1, steps)}
    everything = RolloutSet.concat(run.split.train, run.split.calibration, run.split.test)
    run.shortest = task_min_lengths(everything.lengths(), _tasks(everything))
    run.cut_calibration = truncate_to_task_min_length(calibration_scores, _tasks(run.calibration), run.shortest)
    run.cut_test = truncate_to_task_min_length(run.test_scores, _tasks(run.split.test), run.shortest)
    run.result.first_scored_step = first_scored_step(run.cut_test)


def calibrate_stage(run: CellRun) -> None:
    """A functional-CP threshold per α and rule (band, the headline, and pointwise) on the calibration scores."""
    for method in METHODS:
        run.thresholds[method], na = calibrate_alphas(run.cut_calibration, run.cell.alphas, method)
        setattr(run.result, "alphas_na" if method == HEADLINE_METHOD else f"alphas_na_{method}", na)
    run.result.thresholds = {str(alpha): cp.to_state() for alpha, cp in run.thresholds[HEADLINE_METHOD].items()}


def evaluate_stage(run: CellRun) -> None:
    """Metrics per rule and α on the test set (and under the detector's native rule, where it declares one),
    and the per-rollout columns with each first alarm at the first calibrated α."""
    test, labels = run.split.test, run.split.test.labels()
    for method, thresholds in run.thresholds.items():
        setattr(run.result, METRICS_KEY[method], {str(alpha): evaluate(run.cut_test, labels, cp,
                                                                        seed=run.cell.seed).as_dict()
                                                   for alpha, cp in thresholds.items()})
    if run.capabilities.native_calibration:
        run.result.native, run.result.native_alphas_na = _native_metrics(
            run.detector, run.split.calibration, test, run.cell.alphas, run.shortest)
    first = next(iter(run.thresholds[HEADLINE_METHOD].values()))
    run.columns = {"episode_id": test.episode_ids, "label": labels.tolist(), "scores": run.test_scores,
                   "length": test.lengths().tolist(), "scored_length": [len(curve) for curve in run.cut_test],
                   "failure_mode": [info.failure_mode for info in test.infos],
                   "failure_onset": [info.failure_onset for info in test.infos],
                   "alarm_step": [first.alarm_step(curve) for curve in run.cut_test]}


def diagnose_stage(run: CellRun) -> None:
    """Each test rollout's diagnosed mode and normalised signals, for detectors that declare them."""
    test, detector = run.split.test, run.detector
    run.columns["diagnosed_mode"] = [None] * len(test)
    run.columns["signals"] = [None] * len(test)
    if run.capabilities.diagnosis:
        detector.calibrate(run.split.calibration, alpha=next(iter(run.thresholds[HEADLINE_METHOD])))
        run.columns["diagnosed_mode"] = [diagnosis.mode for diagnosis in detector.diagnose(test)]
    if run.capabilities.signals:
        run.columns["signals"] = list(detector.normalised_signals(test))
        run.result.signal_names = list(detector.signal_names)


def time_stage(run: CellRun) -> None:
    """The median cost of one online monitor update, for detectors that declare a streaming monitor (None
    for the others)."""
    run.result.timings["monitor_step_us"] = (_monitor_step_us(run.detector, run.calibration[0])
                                             if run.capabilities.streaming else None)


#: A cell's stages, in order: each a function of the :class:`CellRun`, testable alone.
STAGES: tuple[tuple[str, Callable[[CellRun], None]], ...] = (
    ("split", split_stage), ("fit", fit_stage), ("score", score_stage), ("calibrate", calibrate_stage),
    ("evaluate", evaluate_stage), ("diagnose", diagnose_stage), ("time", time_stage),
)


def calibrate_alphas(calibration_scores: list[np.ndarray], alphas: Sequence[float], method: str = HEADLINE_METHOD
                     ) -> tuple[dict[float, FunctionalCP], dict[str, str]]:
    """A FunctionalCP (``method``) per α the calibration successes can support, and why the others are n/a.

    α = 0.05 needs 27 successes with the band (19 pointwise); a cell whose calibration set holds fewer still
    reports AUC and the larger α. With no α feasible under the headline rule the cell is n/a.
    """
    thresholds, not_applicable = {}, {}
    for alpha in alphas:
        try:
            thresholds[alpha] = FunctionalCP(alpha, method=method).fit(calibration_scores)
        except CalibrationSizeError as error:
            not_applicable[str(alpha)] = str(error)
    if not thresholds and method == HEADLINE_METHOD:
        raise NotApplicableError(f"n/a: {next(iter(not_applicable.values()))}")
    return thresholds, not_applicable


def _spec(cell: Cell) -> Any:
    """The detector's :class:`~harness.plugins.PluginSpec`: what its plugin declares."""
    from harness.registry import default_registry

    return default_registry().entry("detectors", cell.detector_id).spec


def check_training_outcomes(train: RolloutSet, needs: str, detector: str) -> None:
    """Refuse, as n/a, a training set that lacks an outcome the detector's ``fit`` declares it needs."""
    labels = set(train.labels().tolist())
    if needs == "both" and len(labels) < 2:
        held = "successes" if labels == {0} else "failures"
        raise NotApplicableError(f"n/a: {detector} trains on successes and failures, and the training set holds "
                                 f"only {held} ({len(train)} episodes)")
    if needs == "successes" and 0 not in labels:
        raise NotApplicableError(f"n/a: {detector} trains on successes, and the training set holds none "
                                 f"({len(train)} episodes)")


def _monitor_step_us(detector: Any, rollout: Rollout) -> float:
    """Median cost of one online monitor update over a rollout of a training policy (µs)."""
    monitor = detector.monitor(source=rollout.info().source)
    costs = []
    for record in step_records(rollout):
        started = time.perf_counter_ns()
        monitor.update(record)
        costs.append(time.perf_counter_ns() - started)
    return float(np.median(costs)) / 1e3


def _tasks(rollouts: RolloutSet) -> list[str]:
    return [info.task for info in rollouts.infos]


def _native_metrics(detector: NativelyCalibrated, calibration: RolloutSet, test: RolloutSet,
                    alphas: Sequence[float], shortest: dict[str, int]) -> tuple[dict[str, Any], dict[str, str]]:
    """BA versus progress and first-alarm statistics under the detector's own rule, per α it can calibrate.

    An α whose rule needs more calibration successes than there are is left out, with the reason in the
    second dict (as ``alphas_na`` does for the functional CP).
    """
    labels = test.labels()
    out, not_applicable = {}, {}
    for alpha in alphas:
        try:
            detector.calibrate_native(calibration, alpha=alpha)
        except CalibrationSizeError as error:
            not_applicable[str(alpha)] = str(error)
            continue
        progress = np.full(len(test), np.nan)
        for index, (step, info) in enumerate(zip(detector.native_alarm_steps(test), test.infos)):
            length = shortest[info.task]
            if step is not None and step < length:
                progress[index] = progress_of(length)[step]
        out[str(alpha)] = {"ba_vs_progress": dict(zip(map(str, PROGRESS_POINTS), balanced_accuracy_vs_progress(
            progress, labels, PROGRESS_POINTS).tolist())), **alarm_stats(progress, labels).as_dict()}
    return out, not_applicable
