"""The Tri-Info family's report section: its metric-set ablation, GRU against LogReg, W and k sweeps, and the
metric correlations of each store. Registered through ``failbench_register_report_sections`` like any
plugin's section (:mod:`harness.report.sections`); ``harness.report`` itself knows none of these ids or
parameters.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from harness.info.metrics import METRICS, TRIPLET
from harness.report.sections import ReportSection, ReportTable, RunTables
from harness.report import slug
from harness.report.tables import mean_std, mean_std_pivot, one_row_per_cell

#: The detector ids of the per-signal GRU pipeline on information metrics, and the memoryless models.
GRU_IDS = ("tri-info", "tri-info-8", "info:*")
LOGREG_ID = "logreg"
SWEPT = {"window": "window W (steps)", "k": "k (neighbours)"}
_SWEEP_TITLES = {"window": "Sensitivity to the window W (AUC)", "k": "Sensitivity to k, the neighbour count (AUC)"}


class TriInfoSection(ReportSection):
    """Tri-Info's studies, built when a GRU or LogReg cell on the information metrics ran."""

    detectors = (*GRU_IDS, LOGREG_ID, "tri-info-summary")

    def tables(self, run: RunTables) -> list[ReportTable]:
        cells = _with_signal_params(one_row_per_cell(run.cells_of(self.detectors)))
        gru = cells[cells["detector_id"].map(lambda d: d in ("tri-info", "tri-info-8") or d.startswith("info:"))]
        ablation, versus = ablation_table(gru), logreg_vs_gru_table(gru, cells[cells["detector_id"] == LOGREG_ID])
        out = [
            ReportTable("ablation", "Tri-Info metric sets (AUC, ID and OOD protocols)", ablation,
                        "At the default W and k, on the protocols where more than one metric set ran. triplet: "
                        "H(A), I(A;A'), I(S,S';A); all eight: the whole family; single: one metric.",
                        _board(ablation, ["group", "metrics"], "setting")),
            ReportTable("logreg_vs_gru", "One metric: GRU against logistic regression (AUC)", versus,
                        "The same single metric fed to the per-signal GRU or to a memoryless logistic regression, "
                        "on both AUCs: max-pooled (the leaderboard's) and per-step over all scored rollout-steps "
                        "(the paper's).", _board(versus, ["metric", "model", "measure"], "setting")),
        ]
        for parameter, other in (("window", "k"), ("k", "window")):
            table = sensitivity_table(cells, parameter)
            out.append(ReportTable(f"sensitivity_{parameter}", _SWEEP_TITLES[parameter], table,
                                   f"{other} held at its most common (default) value; one row per protocol and "
                                   f"metric set.", _board(table, ["protocol_label", "metrics"], parameter)))
        return out

    def figures(self, run: RunTables, tables: list[ReportTable], out: Path) -> list[Path]:
        drawn = []
        for table in tables:
            parameter = table.name.removeprefix("sensitivity_")
            if parameter in SWEPT and not table.table.empty:
                drawn.append(plot_sensitivity(table.table, parameter, out / f"sensitivity_{parameter}.png"))
        if run.read_stores:
            for name, path in run.progress(sorted(run.store_paths.items()), "metric correlations"):
                drawn += store_signal_figures(path, out, name, run.seed)
        return drawn


def _with_signal_params(cells: pd.DataFrame) -> pd.DataFrame:
    """The cells with their window, k and metric set (comma-joined) as columns, read from their parameters."""
    params = cells["params"]
    metrics = params.map(lambda p: ",".join(p["metrics"]) if isinstance(p.get("metrics"), (list, tuple)) else None)
    return cells.assign(window=params.map(lambda p: p.get("window")), k=params.map(lambda p: p.get("k")),
                        metrics=metrics)


def _board(table: pd.DataFrame, index: list[str], columns: str) -> pd.DataFrame | None:
    if table.empty:
        return None
    wide = mean_std_pivot(table, index, columns, "auc")
    wide.columns.name = None
    return wide.reset_index()


def _mode(values: pd.Series) -> float:
    counts = values.value_counts()
    return counts.index[0] if len(counts) else np.nan


def _setting(ood: pd.Series) -> pd.Series:
    return ood.map({False: "ID", True: "OOD"})


def sensitivity_table(cells: pd.DataFrame, parameter: str) -> pd.DataFrame:
    """AUC against ``parameter`` (``window`` or ``k``) for each detector id, metric set and protocol that varies it.

    The other of the two is held at its most common value in the line (a W sweep at the default k and a
    k sweep at the default W can share the default cell); cells of another metric set (a single-metric
    ablation of the same detector) are lines of their own.
    """
    other = {"window": "k", "k": "window"}[parameter]
    per_cell = cells.dropna(subset=[parameter]).assign(metrics=lambda f: f["metrics"].fillna(""))
    keys = ["detector_id", "metrics", "protocol_label"]
    held = per_cell[other].isna() | (per_cell[other] == per_cell.groupby(keys)[other].transform(_mode))
    per_cell = per_cell[held]
    varied = per_cell.groupby(keys)[parameter].transform("nunique") > 1
    table = mean_std(per_cell[varied], [*keys, parameter], "auc")
    return table.astype({parameter: int})


def logreg_vs_gru_table(gru: pd.DataFrame, logreg: pd.DataFrame) -> pd.DataFrame:
    """Single-metric AUC of a logistic regression against the GRU pipeline, ID and OOD, on both AUCs.

    ``measure`` is ``max-pooled`` (each rollout's largest score, the leaderboard's AUC) or ``per-step`` (all
    scored rollout-steps, the paper's metric for its LogReg figures), so the two models are compared on the
    same metric, both ways.
    """
    both = pd.concat([gru.assign(model="GRU"), logreg.assign(model="LogReg")], ignore_index=True)
    single = both.dropna(subset=["metrics"])
    single = single[~single["metrics"].str.contains(",")]
    single = single.assign(setting=_setting(single["ood"]))
    long = pd.concat([single.assign(measure="max-pooled"),
                      single.assign(measure="per-step", auc=single["auc_per_step"])], ignore_index=True)
    return mean_std(long, ["metrics", "model", "measure", "setting"], "auc").rename(columns={"metrics": "metric"})


def metric_group(metrics: str) -> str:
    """The ablation row a metric set belongs to."""
    names = metrics.split(",")
    if tuple(names) == TRIPLET:
        return "triplet"
    if sorted(names) == sorted(METRICS):
        return "all eight"
    return {1: "single", 2: "pair"}.get(len(names), f"{len(names)} metrics")


def ablation_table(gru: pd.DataFrame) -> pd.DataFrame:
    """GRU-pipeline AUC by metric set (triplet, pairs, singles, all eight), ID and OOD.

    Only cells at the protocol's most common W and k count, so W and k sweeps do not blur the triplet's row,
    and only protocols where more than one metric set ran, so every row averages the same protocols.
    """
    tri = gru.dropna(subset=["metrics"])
    for parameter in ("window", "k"):
        tri = tri[tri[parameter] == tri.groupby("protocol_label")[parameter].transform(_mode)]
    tri = tri[tri.groupby("protocol_label")["metrics"].transform("nunique") > 1]
    tri = tri.assign(group=tri["metrics"].map(metric_group), setting=_setting(tri["ood"]))
    return mean_std(tri, ["group", "metrics", "setting"], "auc")


def plot_sensitivity(table: pd.DataFrame, parameter: str, path: Path) -> Path:
    """AUC against a swept parameter, one line per (detector, metric set, protocol); the triplet goes unnamed."""
    from harness.plots import pyplot, save_figure

    plt = pyplot()
    figure, axis = plt.subplots(figsize=(5, 3.4))
    for (detector, metrics, protocol), line in table.groupby(["detector_id", "metrics", "protocol_label"]):
        named = f" [{metrics}]" if metrics and metrics != ",".join(TRIPLET) else ""
        axis.errorbar(line[parameter], line["auc_mean"], yerr=line["auc_std"].fillna(0), marker="o", capsize=3,
                      label=f"{detector}{named} / {protocol}")
    axis.set_xlabel(SWEPT[parameter])
    axis.set_ylabel("AUC")
    axis.legend(fontsize=7)
    figure.tight_layout()
    return save_figure(figure, path)


def store_signal_figures(store_path: Path, out: Path, name: str, seed: int) -> list[Path]:
    """The eight metrics' pooled correlation (CSV and heatmap) and the triplet's traces by outcome, for one
    store (PCA projection per policy)."""
    from harness.atomic import atomic_write_text
    from harness.data import RolloutStore
    from harness.info import metric_correlation, per_policy_normalised_metrics
    from harness.plots import plot_metric_correlation, plot_signal_traces

    signals, labels = per_policy_normalised_metrics(RolloutStore(store_path).read(), projection="pca", seed=seed)
    matrix = metric_correlation(signals)
    csv = out / f"correlation_{slug(name)}.csv"
    atomic_write_text(csv, pd.DataFrame(matrix, index=list(METRICS), columns=list(METRICS)).to_csv())
    heatmap = plot_metric_correlation(matrix, METRICS, out / f"correlation_{slug(name)}.png",
                                      title=f"Pooled correlation of the eight metrics: store {name!r}")
    triplet = [METRICS.index(metric) for metric in TRIPLET]
    traces = plot_signal_traces([s[:, triplet] for s in signals], labels, TRIPLET, out / f"traces_{slug(name)}.png")
    return [csv, heatmap, traces]
