"""``failbench report RUN_DIR``: the tables of a protocol-matrix run as CSV and its figures as PNG.

:func:`build_tables` computes every table from the run directory: the core
tables every detector gets (:mod:`harness.report.tables`), then the tables of
each plugin's report section whose detectors ran
(:mod:`harness.report.sections`; Tri-Info's ablations and sweeps are one).
:func:`write_report` writes them, and the figures drawn from them, to
``RUN_DIR/report`` with an ``index.json`` listing what was written; a table
with no rows is named under ``files["empty"]`` instead of written.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from harness.atomic import atomic_write, atomic_write_text
from harness.errors import FailbenchError, RunDirectoryError
from harness.report import figures, tables
from harness.report.frame import cells_frame, plugins_frame, rollouts_frame, status_frame
from harness.report.sections import Progress, ReportSection, ReportTable, RunTables, no_progress
from harness.results import RunManifest
from harness.rundir import read_run

__all__ = ["Report", "ReportSectionError", "RunDirectoryError", "build_tables", "write_report", "write_tables"]


#: The report's file of every test rollout's max-pooled score (:attr:`Report.pooled`).
POOLED_FILE = "pooled_scores.parquet"


class ReportSectionError(FailbenchError, ValueError):
    """A plugin's report section that cannot be built, or whose table names clash; the message names it."""


@dataclass
class Report:
    """The tables of a run, and the files written for them.

    ``tables`` holds the core tables and every section's by name; ``sections`` maps each plugin section
    that applied (its registry id) to its tables, in order, for the leaderboard's pages; ``pooled`` is every
    test rollout's max-pooled score (:func:`harness.report.tables.pooled_scores`), written as
    ``pooled_scores.parquet``. ``manifest`` is the run's, None for a board merged from published ones.
    """

    tables: dict[str, pd.DataFrame]
    manifest: RunManifest | None
    files: dict[str, list[str]] = field(default_factory=lambda: {"csv": [], "png": [], "empty": []})
    sections: dict[str, list[ReportTable]] = field(default_factory=dict)
    pooled: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=tables.POOLED_COLUMNS))


def build_tables(run_dir: str | os.PathLike[str], *, read_stores: bool = True, seed: int = 0,
                 progress: Progress = no_progress) -> Report:
    """Every report table of ``run_dir``: the core tables, then those of the plugin sections that apply."""
    return _build(run_dir, read_stores=read_stores, seed=seed, progress=progress)[0]


def _build(run_dir: str | os.PathLike[str], *, read_stores: bool, seed: int, progress: Progress
           ) -> tuple[Report, RunTables, list[ReportSection]]:
    """The report's tables, the frames the sections read, and the sections that applied (in
    ``report.sections`` order)."""
    run_result = read_run(run_dir)
    manifest = run_result.manifest
    planned = manifest.planned_slots()
    results, unplanned = [], []
    for result in run_result.cells:
        (results if result.slot in planned else unplanned).append(result)
    cells = cells_frame(results)
    rollouts = tables.with_pooled(rollouts_frame(run_dir, results))
    pooled = tables.pooled_scores(cells, rollouts)
    built = {
        "status": status_frame(results, unplanned),
        "plugins": plugins_frame(results),
        "ranking": tables.ranking_table(pooled),
        "auc": tables.auc_table(cells, pooled),
        "alpha": tables.alpha_table(cells),
        "ba_curves": tables.ba_curve_table(cells),
        "calibration": tables.calibration_table(cells),
        "calibration_pointwise": tables.calibration_table(cells, "fcp-pointwise"),
        "floor": tables.floor_table(cells, rollouts),
        "best_other": tables.best_other_table(cells, rollouts),
        "headroom": tables.headroom_table(cells),
        "scoring_start": tables.scoring_start_table(cells),
        "latency": tables.latency_table(cells),
        "compute": tables.compute_table(cells),
        "attribution_accuracy": tables.attribution_accuracy(rollouts),
        "attribution_confusion": tables.attribution_confusion(rollouts),
        "lead_time": tables.lead_time_table(rollouts),
        "auc_by_mode": tables.mode_auc_table(cells, rollouts),
    }
    report = Report(built, manifest, pooled=pooled)
    run = RunTables(Path(run_dir), manifest, cells, rollouts, _store_paths(manifest), read_stores, seed, progress)
    applied = []
    for section_id, section in _sections():
        if not section.applies(run):
            continue
        try:
            contributed = section.tables(run)
        except Exception as error:
            raise ReportSectionError(f"report section {section_id!r} ({type(section).__name__}) failed on {run_dir}: "
                                     f"{type(error).__name__}: {error}") from error
        for table in contributed:
            if table.name in report.tables:
                raise ReportSectionError(f"report section {section_id!r}: table name {table.name!r} is already "
                                         f"taken; name the section's tables uniquely")
            report.tables[table.name] = table.table
        report.sections[section_id] = contributed
        applied.append(section)
    return report, run, applied


def _sections() -> list[tuple[str, ReportSection]]:
    """Every registered report section, built (see :mod:`harness.report.sections`)."""
    from harness.registry import default_registry

    registry = default_registry()
    out = []
    for section_id in registry.ids("report_sections"):
        section = registry.make("report_sections", section_id)
        if not isinstance(section, ReportSection):
            raise ReportSectionError(f"report section {section_id!r}: its target must build a "
                                     f"harness.report.sections.ReportSection, got {type(section).__name__}")
        out.append((section_id, section))
    return out


def slug(text: str) -> str:
    """A file-name-safe form of a protocol or detector label."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-").lower() or "unnamed"


def write_report(run_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
                 store_figures: bool = True, seed: int = 0, progress: Progress = no_progress) -> Report:
    """Write every table with rows as CSV and the figures as PNG into ``out`` (default ``RUN_DIR/report``).

    A table with no rows (the sensitivity tables of a matrix that sweeps nothing, say) is not written; its name
    is listed under ``files["empty"]`` and in ``index.json``. ``store_figures`` lets report sections draw
    figures that read the stores' episodes (slow; Tri-Info's metric correlation per store is one).
    """
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    report, run, applied = _build(run_dir, read_stores=store_figures, seed=seed, progress=progress)
    write_tables(report, out)
    curves = report.tables["ba_curves"]
    for protocol in progress(sorted(curves["protocol_label"].unique()), "BA curves"):
        report.files["png"].append(figures.plot_ba_curves(curves, protocol, out / f"ba_{slug(protocol)}.png").name)
    confusion = report.tables["attribution_confusion"]
    for detector in sorted(confusion["detector"].unique()):
        report.files["png"].append(figures.plot_confusion(confusion, detector,
                                                          out / f"confusion_{slug(detector)}.png").name)
    for section, contributed in zip(applied, report.sections.values()):
        for path in section.figures(run, contributed, out):
            report.files["png" if path.suffix == ".png" else "csv"].append(path.name)
    atomic_write_text(out / "index.json", json.dumps({"run": str(run_dir), "hash": report.manifest.hash,
                                                "files": report.files}, indent=1))
    return report


def write_tables(report: Report, out: Path) -> None:
    """Every table of ``report`` with rows as ``out/NAME.csv`` (an empty one is listed under ``files["empty"]``
    instead) and the pooled scores as ``out/pooled_scores.parquet``; shared by a run's report and a merged
    board's."""
    for name, table in report.tables.items():
        if table.empty:  # e.g. the sensitivity tables of a matrix that sweeps no window
            report.files["empty"].append(name)
            continue
        path = out / f"{name}.csv"
        _write_csv(table, path)
        report.files["csv"].append(path.name)
    atomic_write(out / POOLED_FILE, lambda path: report.pooled.to_parquet(path, index=False))


def _store_paths(manifest: RunManifest) -> dict[str, Path]:
    matrix = manifest.matrix
    root = Path(matrix.get("root", "."))
    return {name: (Path(p) if Path(p).is_absolute() else root / p) for name, p in matrix["stores"].items()}


def _write_csv(table: pd.DataFrame, path: Path, index: bool = False) -> None:
    atomic_write_text(path, table.to_csv(index=index))
