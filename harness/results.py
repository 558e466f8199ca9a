"""What ``failbench run`` produces, as typed records: a :class:`CellResult` per cell (its ``result.json``), a
:class:`RunManifest` (``matrix.json``), a :class:`RunSummary` (``summary.json``) and the :class:`RunResult`
that holds them all. :mod:`harness.rundir` writes and reads them; nothing else parses those files.

**The cell result schema** (version :data:`RESULT_SCHEMA_VERSION`): every field of :class:`CellResult` says, in
its metadata, what it holds and for which :class:`Status` a result always carries it (:data:`RESULT_FIELDS`;
the README's "Run directory" section is checked against it). A result's JSON leaves out the fields that do not
apply (None); :meth:`CellResult.from_json` refuses a missing field, an unknown key, an unknown status or a
newer schema version, naming the file. Nested values (per-α metrics, timings, sizes) are plain JSON objects
whose keys the field docs name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from harness.errors import RunDirectoryError

RESULT_SCHEMA_VERSION = 1


class Status(StrEnum):
    """A cell's outcome: metrics computed, the detector does not apply (the reason says why), or a failure
    (kept with its traceback and retried by the next run)."""

    OK = "ok"
    NOT_APPLICABLE = "n/a"
    ERROR = "error"


_ALL, _OK, _NOT_OK = frozenset(Status), frozenset({Status.OK}), frozenset({Status.NOT_APPLICABLE, Status.ERROR})


def _field(doc: str, always_for: frozenset[Status] = frozenset(), *, nullable: bool = False, **default: Any) -> Any:
    """A :class:`CellResult` field documented by ``doc``, always present in results of the ``always_for``
    statuses (elsewhere None, left out of the JSON); ``nullable`` where null is a value it may hold even then."""
    if not default and always_for != _ALL:
        default = {"default": None}
    return field(metadata={"doc": doc, "always_for": always_for, "nullable": nullable}, **default)


@dataclass
class CellResult:
    """One cell's result (``result.json``). The header fields (every status) say which cell it is and what
    made it; the ``ok`` fields hold what it measured; ``reason``/``stage`` say why another cell did not."""

    cell: str = _field("the content key: configuration, episodes and code", _ALL)
    status: Status = _field("ok, n/a or error (Status)", _ALL)
    protocol: str = _field("the protocol's name in the matrix", _ALL)
    protocol_label: str = _field("the protocol's name with its kind, as tables show it", _ALL)
    kind: str = _field("the protocol kind (harness.protocols.splits.KINDS)", _ALL)
    ood: bool = _field("whether the protocol is out of distribution (every kind but in-domain)", _ALL)
    detector: str = _field("the detector's label (its id, plus swept values)", _ALL)
    detector_id: str = _field("the registered detector id", _ALL)
    params: dict[str, Any] = _field("the parameters the matrix set, with the plugin's ood_params filled in", _ALL)
    seed: int = _field("the split and fit seed", _ALL)
    alphas: list[float] = _field("the matrix's α", _ALL)
    versions: dict[str, str] = _field("failbench, python, numpy, torch, scikit-learn and numba versions", _ALL)
    provenance: dict[str, Any] = _field("the plugin's distribution, version and code hash, and failbench's core "
                                        "code hash", _ALL)
    floor: str | None = _field("the id of the detector's declared sanity floor, or null", _ALL, nullable=True)
    summary: str = _field("the plugin's one-line summary", _ALL)
    schema_version: int = _field("this layout's version (RESULT_SCHEMA_VERSION)", _ALL,
                                 default=RESULT_SCHEMA_VERSION)
    floor_match: list[str] = _field("the parameters a floor cell must share with this one", _ALL,
                                    default_factory=list)
    reason: str | None = _field("why the cell is n/a, or the error", _NOT_OK)
    stage: str | None = _field("the stage that raised (harness.protocols.cells.STAGES), or timeout / crash where "
                               "the executor lost the cell", _NOT_OK)
    traceback: str | None = _field("the error's traceback", frozenset({Status.ERROR}))
    sizes: dict[str, int] | None = _field("train, calibration and test sizes, their successes, successes moved to "
                                          "calibration", _OK)
    tasks: dict[str, list[str]] | None = _field("the tasks of the train, calibration and test sets, and the "
                                                "held_out ones of an unseen-task protocol (results written since it was added)")
    resolved_params: dict[str, Any] | None = _field("every parameter of the built detector", _OK)
    timings: dict[str, float | None] | None = _field("fit_s, score_s, score_per_step_us, monitor_step_us (null "
                                                     "without a streaming monitor)", _OK)
    fit_notes: dict[str, Any] | None = _field("facts about the fit the detector reports", _OK)
    first_scored_step: int | None = _field("the earliest step with a score on the test set (NaN before it), null "
                                           "if none is scored", _OK, nullable=True)
    metrics: dict[str, dict[str, Any]] | None = _field(
        "per α: AUC (max-pooled, per-step), TPR, TNR, BA, BA versus progress, calibration check, ... under the "
        "band rule", _OK)
    metrics_pointwise: dict[str, dict[str, Any]] | None = _field("the same under the paper's pointwise rule", _OK)
    alphas_na: dict[str, str] | None = _field("α the calibration successes cannot support under the band rule, "
                                              "with why", _OK)
    alphas_na_pointwise: dict[str, str] | None = _field("the same under the pointwise rule", _OK)
    thresholds: dict[str, dict[str, Any]] | None = _field("per α, the band rule's fitted threshold", _OK)
    signal_cache: dict[str, int] | None = _field("hits and misses in the windowed-signal cache", _OK)
    native: dict[str, dict[str, Any]] | None = _field("per α, metrics under the detector's native alarm rule")
    native_alphas_na: dict[str, str] | None = _field("α the native rule cannot calibrate, with why")
    signal_names: list[str] | None = _field("the detector's per-step signals, for those that declare signals")
    reference: str | None = _field("ceiling or floor, for a reference detector (PluginSpec.reference): not ranked, "
                                   "it frames the others")

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    @property
    def finished(self) -> bool:
        """ok or n/a: a rerun skips it (an error is retried)."""
        return self.status in (Status.OK, Status.NOT_APPLICABLE)

    @property
    def slot(self) -> tuple[str, str, int]:
        """(protocol, detector label, seed): a run folder holds one result per slot."""
        return self.protocol, self.detector, self.seed

    def check(self, where: str | Path = "cell result") -> CellResult:
        """This result, if it carries every field its status needs; else :class:`RunDirectoryError` naming
        ``where`` and the fields."""
        missing = [f.name for f in dataclasses.fields(self) if self.status in f.metadata["always_for"]
                   and getattr(self, f.name) is None and not f.metadata["nullable"]]
        if missing:
            raise RunDirectoryError(f"{where}: a cell result with status {self.status.value!r} lacks {missing}")
        return self

    def to_json(self) -> dict[str, Any]:
        """The ``result.json`` object: every field that applies (one its status need not carry is left out
        when None)."""
        self.check()
        return {f.name: (value.value if isinstance(value, Status) else value) for f in dataclasses.fields(self)
                if (value := getattr(self, f.name)) is not None or self.status in f.metadata["always_for"]}

    @classmethod
    def from_json(cls, data: Any, path: Path) -> CellResult:
        """The result in ``data`` (a parsed ``result.json`` at ``path``), checked against the schema.

        A result written before the schema was versioned counts as version 1; one of a newer version than
        this failbench reads is refused, as is a missing field, an unknown key or an unknown status.
        """
        if not isinstance(data, dict):
            raise RunDirectoryError(f"{path}: a cell result must be a JSON object, got {type(data).__name__}")
        version = data.get("schema_version", 1)
        if not isinstance(version, int) or version > RESULT_SCHEMA_VERSION:
            raise RunDirectoryError(f"{path}: result schema version {version!r} is newer than this failbench "
                                    f"reads ({RESULT_SCHEMA_VERSION}); upgrade failbench")
        try:
            status = Status(data.get("status"))
        except ValueError:
            raise RunDirectoryError(f"{path}: status {data.get('status')!r} is none of "
                                    f"{[s.value for s in Status]}") from None
        unknown = sorted(set(data) - set(RESULT_FIELDS))
        if unknown:
            raise RunDirectoryError(f"{path}: unknown key(s) {unknown} in a schema-{version} cell result")
        missing = [name for name, (_, always_for) in RESULT_FIELDS.items()
                   if status in always_for and name not in data and name != "schema_version"]
        if missing:
            raise RunDirectoryError(f"{path}: a cell result with status {status.value!r} lacks {missing}; delete "
                                    f"{path.parent} to run that cell again")
        return cls(**{**data, "status": status, "schema_version": RESULT_SCHEMA_VERSION})


#: Every key of a cell's ``result.json``: (what it holds, the statuses whose results always carry it).
RESULT_FIELDS: dict[str, tuple[str, frozenset[Status]]] = {
    f.name: (f.metadata["doc"], f.metadata["always_for"]) for f in dataclasses.fields(CellResult)}


@dataclass(frozen=True)
class RunManifest:
    """A run's ``matrix.json``: the validated matrix and its hash, the package versions, each store's episode
    fingerprint, and per detector id the plugin provenance its cells were keyed by."""

    matrix: dict[str, Any]
    hash: str
    stores: dict[str, str]
    versions: dict[str, str]
    provenance: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: Any, path: Path) -> RunManifest:
        """The manifest in ``data`` (parsed from ``path``); a missing or unknown key is an error naming it."""
        names = {f.name for f in dataclasses.fields(cls)}
        required = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING}
        if not isinstance(data, dict) or required - set(data) or set(data) - names:
            found = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise RunDirectoryError(f"{path}: a run manifest holds {sorted(required)} (and provenance), found "
                                    f"{found}; rerun `failbench run` with the same matrix to rewrite it")
        return cls(**data)

    def planned_slots(self) -> set[tuple[str, str, int]]:
        """The (protocol, detector label, seed) slots that the run's matrix plans, the ones its report covers.

        A run folder keeps cells that a later, narrower matrix no longer plans (a protocol, detector or seed
        taken out); they are not part of this run. The matrix was validated when the run wrote it, so it is
        rebuilt here without validation, which would need every detector plugin installed.
        """
        from harness.protocols.matrix import DetectorConfig, Matrix, ProtocolConfig, expand

        matrix = Matrix.model_construct(**{**self.matrix,
                                           "protocols": [ProtocolConfig.model_construct(**protocol)
                                                         for protocol in self.matrix["protocols"]],
                                           "detectors": [DetectorConfig.model_construct(**detector)
                                                         for detector in self.matrix["detectors"]]})
        return {cell.slot for cell in expand(matrix)}


@dataclass(frozen=True)
class RunSummary:
    """A run's ``summary.json``: cells in the matrix, those already finished before this run, the counts of
    this run's cells by status, and this run's wall time."""

    total: int
    skipped: int
    counts: dict[str, int]
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RunResult:
    """A whole run directory: where it is, its manifest and every cell result in key order."""

    path: Path
    manifest: RunManifest
    cells: list[CellResult]

    def ok_cells(self) -> list[CellResult]:
        """The cells that computed metrics."""
        return [cell for cell in self.cells if cell.ok]
