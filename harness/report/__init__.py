"""``failbench report RUN_DIR``: the tables of a protocol-matrix run as CSV and its figures as PNG.

:func:`build_tables` computes every table from the run directory;
:func:`write_report` writes them (and the figures drawn from them) to
``RUN_DIR/report`` with an ``index.json`` listing what was written. Tables
whose cells the matrix did not include (no sweep over k, no single-metric
LogReg cells) are written empty rather than left out, so a script reading
the report finds every file.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from harness.atomic import atomic_write_text
from harness.report import figures, tables
from harness.report.frame import (
    RunDirectoryError,
    cells_frame,
    plugins_frame,
    read_run,
    rollouts_frame,
    status_frame,
)

__all__ = ["Report", "RunDirectoryError", "build_tables", "write_report"]

Progress = Callable[[Iterable[Any], str], Iterable[Any]]


def _quiet(items: Iterable[Any], description: str) -> Iterable[Any]:
    return items


@dataclass
class Report:
    """The tables of a run, and the files written for them."""

    tables: dict[str, pd.DataFrame]
    manifest: dict[str, Any]
    files: dict[str, list[str]] = field(default_factory=lambda: {"csv": [], "png": [], "empty": []})


def build_tables(run_dir: str | os.PathLike[str]) -> Report:
    """Every report table of ``run_dir`` (see :mod:`harness.report.tables`)."""
    manifest, results = read_run(run_dir)
    cells = cells_frame(results)
    rollouts = rollouts_frame(run_dir, results)
    built = {
        "status": status_frame(results),
        "plugins": plugins_frame(results),
        "auc": tables.auc_table(cells),
        "alpha": tables.alpha_table(cells),
        "ba_curves": tables.ba_curve_table(cells),
        "sensitivity_window": tables.sensitivity_table(cells, "window"),
        "sensitivity_k": tables.sensitivity_table(cells, "k"),
        "logreg_vs_gru": tables.logreg_vs_gru_table(cells),
        "calibration": tables.calibration_table(cells),
        "calibration_pointwise": tables.calibration_table(cells, "fcp-pointwise"),
        "floor": tables.floor_table(cells, rollouts),
        "scoring_start": tables.scoring_start_table(cells),
        "ablation": tables.ablation_table(cells),
        "latency": tables.latency_table(cells),
        "attribution_accuracy": tables.attribution_accuracy(rollouts),
        "attribution_confusion": tables.attribution_confusion(rollouts),
        "lead_time": tables.lead_time_table(rollouts),
    }
    return Report(built, manifest)


def slug(text: str) -> str:
    """A file-name-safe form of a protocol or detector label."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-").lower() or "unnamed"


def write_report(run_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
                 correlation: bool = True, seed: int = 0, progress: Progress = _quiet) -> Report:
    """Write every table with rows as CSV and the figures as PNG into ``out`` (default ``RUN_DIR/report``).

    A table with no rows (the sensitivity tables of a matrix that sweeps nothing, say) is not written; its name
    is listed under ``files["empty"]`` and in ``index.json``.

    ``correlation`` adds, per store, the heatmap of the eight metrics' pooled correlation and the triplet's
    traces for successes against failures (PCA projection per policy), which reads the stores' episodes.
    """
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    report = build_tables(run_dir)
    for name, table in report.tables.items():
        if table.empty:  # e.g. the sensitivity tables of a matrix that sweeps no window
            report.files["empty"].append(name)
            continue
        path = out / f"{name}.csv"
        _write_csv(table, path)
        report.files["csv"].append(path.name)
    curves = report.tables["ba_curves"]
    for protocol in progress(sorted(curves["protocol_label"].unique()), "BA curves"):
        report.files["png"].append(figures.plot_ba_curves(curves, protocol, out / f"ba_{slug(protocol)}.png").name)
    for parameter in ("window", "k"):
        table = report.tables[f"sensitivity_{parameter}"]
        if not table.empty:
            report.files["png"].append(figures.plot_sensitivity(table, parameter, out / f"sensitivity_{parameter}.png"
                                                                ).name)
    confusion = report.tables["attribution_confusion"]
    for detector in sorted(confusion["detector"].unique()):
        report.files["png"].append(figures.plot_confusion(confusion, detector,
                                                          out / f"confusion_{slug(detector)}.png").name)
    if correlation:
        for name, path in progress(sorted(_store_paths(report.manifest).items()), "metric correlations"):
            csv, *figures_written = _store_signals(path, out, name, seed)
            report.files["csv"].append(csv)
            report.files["png"].extend(figures_written)
    atomic_write_text(out / "index.json", json.dumps({"run": str(run_dir), "hash": report.manifest.get("hash"),
                                                "files": report.files}, indent=1))
    return report


def _store_paths(manifest: dict[str, Any]) -> dict[str, Path]:
    matrix = manifest["matrix"]
    root = Path(matrix.get("root", "."))
    return {name: (Path(p) if Path(p).is_absolute() else root / p) for name, p in matrix["stores"].items()}


def _store_signals(store_path: Path, out: Path, name: str, seed: int) -> tuple[str, str, str]:
    """The eight metrics' correlation (CSV and heatmap) and the triplet's traces by outcome, for one store."""
    from harness.data import RolloutStore
    from harness.info import METRICS, TRIPLET, metric_correlation, per_policy_normalised_metrics
    from harness.plots import plot_metric_correlation, plot_signal_traces

    signals, labels = per_policy_normalised_metrics(RolloutStore(store_path).read(), projection="pca", seed=seed)
    matrix = metric_correlation(signals)
    csv = out / f"correlation_{slug(name)}.csv"
    _write_csv(pd.DataFrame(matrix, index=list(METRICS), columns=list(METRICS)), csv, index=True)
    heatmap = plot_metric_correlation(matrix, METRICS, out / f"correlation_{slug(name)}.png",
                                      title=f"Pooled correlation of the eight metrics: store {name!r}")
    triplet = [METRICS.index(metric) for metric in TRIPLET]
    traces = plot_signal_traces([s[:, triplet] for s in signals], labels, TRIPLET, out / f"traces_{slug(name)}.png")
    return csv.name, heatmap.name, traces.name


def _write_csv(table: pd.DataFrame, path: Path, index: bool = False) -> None:
    atomic_write_text(path, table.to_csv(index=index))
