"""Condense a benchmark run into the four comparisons its discussion answers (v1.md, "What reproduces").

    .venv/bin/python benchmarks/suites/findings.py runs/v1/run

Prints Markdown: single-metric GRU against LogReg, the triplet against all eight metrics, the W sweep, and
every default detector's mean AUC per protocol kind and out of distribution (ranked).
All numbers are AUC means over seeds and protocols, read from the run's cells with the report's own tables.
"""

from __future__ import annotations

import sys

import pandas as pd

from harness.info.metrics import TRIPLET
from harness.report import build_tables
from harness.report.frame import cells_frame
from harness.results import CellResult
from harness.rundir import read_results
from harness.report.tables import one_row_per_cell


def _markdown(frame: pd.DataFrame, digits: int = 3) -> str:
    return frame.round(digits).to_markdown()


def gru_against_logreg(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Single-metric AUC, GRU and LogReg side by side per metric, AUC measure and setting, with their difference."""
    wide = tables["logreg_vs_gru"].pivot_table(index=["metric", "measure", "setting"], columns="model",
                                               values="auc_mean")
    wide = wide.reindex(columns=["GRU", "LogReg"])
    return wide.assign(**{"GRU - LogReg": wide["GRU"] - wide["LogReg"]})


def triplet_against_all_eight(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Mean AUC of the triplet and all-eight metric sets, ID and OOD."""
    ablation = tables["ablation"]
    chosen = ablation[ablation["group"].isin(["triplet", "all eight"])]
    return chosen.pivot_table(index="group", columns="setting", values="auc_mean").reindex(columns=["ID", "OOD"])


def window_sweep(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The triplet's AUC against W per protocol, and their mean; empty when the run has no W sweep."""
    sweep = tables["sensitivity_window"]
    sweep = sweep[sweep["metrics"] == ",".join(TRIPLET)]
    if sweep.empty:
        return pd.DataFrame()
    wide = sweep.pivot_table(index="protocol_label", columns="window", values="auc_mean")
    wide.loc["mean"] = wide.mean()
    return wide


def detectors_by_protocol_kind(results: list[CellResult]) -> pd.DataFrame:
    """Each default detector's mean AUC per protocol kind and over all OOD cells, ranked by the latter."""
    cells = one_row_per_cell(cells_frame(results))
    default = cells[cells["detector"] == cells["detector_id"]]
    wide = default.pivot_table(index="detector", columns="kind", values="auc", aggfunc="mean")
    wide["OOD"] = default[default["ood"]].groupby("detector")["auc"].mean()
    wide["OOD rank"] = wide["OOD"].rank(ascending=False, method="min")
    return wide.sort_values("OOD", ascending=False)


def main(run_dir: str) -> None:
    tables = build_tables(run_dir).tables
    results = read_results(run_dir)
    sections = [
        ("Single metric: GRU against LogReg (AUC)", gru_against_logreg(tables)),
        ("Triplet against all eight (AUC)", triplet_against_all_eight(tables)),
        ("W sweep of the triplet (AUC)", window_sweep(tables)),
        ("Default detectors by protocol kind (AUC)", detectors_by_protocol_kind(results)),
    ]
    for title, frame in sections:
        print(f"### {title}\n\n{_markdown(frame) if not frame.empty else '(not in this run)'}\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
