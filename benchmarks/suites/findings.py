"""Condense a benchmark run into the four comparisons its discussion answers (v1.md, "What reproduces").

    .venv/bin/python benchmarks/suites/findings.py runs/v1/run

Prints Markdown: single-metric GRU against LogReg, the triplet against all eight metrics, the W and k sweeps, and
every default detector's mean AUC per protocol kind and out of distribution (ranked), then Tri-Info against
the best other detector on each out-of-distribution protocol. Means are AUC means over seeds and protocols,
read from the run's cells with the report's own tables; each comparison is followed by its paired gaps per
protocol (max-pooled AUC, paired stratified bootstrap 95% interval over the test rollouts both scored, and
the verdict: ``above``, ``below`` or ``indistinguishable``), from
:func:`harness.report.tables.paired_gaps_table`.
"""

from __future__ import annotations

import fnmatch
import sys

import pandas as pd

from harness.info.metrics import TRIPLET
from harness.report import build_tables
from harness.report.frame import cells_frame, rollouts_frame
from harness.report.tables import one_row_per_cell, paired_gaps_table
from harness.results import CellResult
from harness.rundir import read_results
from plugins.detectors.report import GRU_IDS, LOGREG_ID, metric_group

GAP_COLUMNS = ["protocol_label", "detector", "other", "auc", "other_auc", "gap", "gap_low", "gap_high", "verdict"]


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


def parameter_sweep(tables: dict[str, pd.DataFrame], parameter: str) -> pd.DataFrame:
    """The triplet's AUC against ``parameter`` (``window`` or ``k``, the other held at its default) per
    protocol, and their mean; empty when the run does not sweep it."""
    sweep = tables.get(f"sensitivity_{parameter}", pd.DataFrame())
    if sweep.empty:
        return pd.DataFrame()
    sweep = sweep[sweep["metrics"] == ",".join(TRIPLET)]
    if sweep.empty:
        return pd.DataFrame()
    wide = sweep.pivot_table(index="protocol_label", columns=parameter, values="auc_mean")
    wide.loc["mean"] = wide.mean()
    return wide


def detectors_by_protocol_kind(cells: pd.DataFrame) -> pd.DataFrame:
    """Each default detector's mean AUC per protocol kind and over all OOD cells (of a :func:`cells_frame`),
    ranked by the latter; the reference detectors (the ceiling and the chance floor) follow, named by their
    role and not ranked."""
    cells = one_row_per_cell(cells)
    default = cells[cells["detector"] == cells["detector_id"]]
    wide = default.pivot_table(index="detector", columns="kind", values="auc", aggfunc="mean")
    wide["OOD"] = default[default["ood"]].groupby("detector")["auc"].mean()
    roles = default.dropna(subset=["reference"]).groupby("detector")["reference"].first()
    reference = wide.index.isin(roles.index)
    wide["OOD rank"] = wide["OOD"].where(~reference).rank(ascending=False, method="min")
    wide = pd.concat([wide[~reference].sort_values("OOD", ascending=False),
                      wide[reference].sort_values("OOD", ascending=False)])
    wide.index = [f"{name} ({roles[name]})" if name in roles.index else name for name in wide.index]
    return wide.rename_axis("detector")


def signal_cells(cells: pd.DataFrame) -> pd.DataFrame:
    """One row per ok cell of the information-metric detectors (of a :func:`cells_frame`), with its window, k
    and metric set (comma-joined) read from its parameters, and ``model``: ``GRU`` (the per-signal GRU
    pipeline) or ``LogReg``."""
    cells = one_row_per_cell(cells)
    model = cells["detector_id"].map(lambda d: "GRU" if any(fnmatch.fnmatchcase(d, p) for p in GRU_IDS)
                                     else "LogReg" if d == LOGREG_ID else None)
    cells = cells.assign(model=model).dropna(subset=["model"])
    params = cells["params"]
    return cells.assign(window=params.map(lambda p: p.get("window")), k=params.map(lambda p: p.get("k")),
                        metrics=params.map(lambda p: ",".join(p["metrics"]) if p.get("metrics") else None))


def comparison_pairs(cells: pd.DataFrame) -> dict[str, list[tuple[str, str]]]:
    """The (detector label, other label) pairs behind each ablation comparison, from the cells' parameters:
    each metric's GRU against its LogReg, the triplet against all eight at the same W and k, and the triplet
    at each W (each k) against the triplet at the run's most common W (k), the default."""
    labels = cells.drop_duplicates("detector")
    gru, logreg = labels[labels["model"] == "GRU"], labels[labels["model"] == "LogReg"]
    single = gru[gru["metrics"].map(lambda m: bool(m) and "," not in m)]
    versus = [(one.detector, memoryless.detector) for one in single.itertuples()
              for memoryless in logreg.itertuples() if memoryless.metrics == one.metrics]
    groups = gru.assign(group=gru["metrics"].map(lambda m: metric_group(m) if m else None))
    triplets, eights = groups[groups["group"] == "triplet"], groups[groups["group"] == "all eight"]
    sets = [(triplet.detector, eight.detector) for triplet in triplets.itertuples() for eight in eights.itertuples()
            if (triplet.window, triplet.k) == (eight.window, eight.k)]
    return {"GRU against LogReg": versus, "triplet against all eight": sets,
            "W against the default W": _against_default(triplets, gru, "window", "k"),
            "k against the default k": _against_default(triplets, gru, "k", "window")}


def _against_default(triplets: pd.DataFrame, gru: pd.DataFrame, parameter: str, held: str) -> list[tuple[str, str]]:
    """Each triplet at another value of ``parameter`` against the triplet at the run's most common value (the
    default), at the same value of ``held``."""
    default = gru[parameter].mode()
    at_default = triplets[triplets[parameter] == default.iloc[0]] if len(default) else triplets[:0]
    return [(swept.detector, base.detector) for swept in triplets.sort_values(parameter).itertuples()
            for base in at_default.itertuples()
            if getattr(swept, parameter) != getattr(base, parameter) and getattr(swept, held) == getattr(base, held)]


def transfer_gaps(tables: dict[str, pd.DataFrame], results: list[CellResult]) -> pd.DataFrame:
    """Tri-Info against the best other ranked detector on every out-of-distribution protocol (the report's
    ``best_other`` table)."""
    ood = {result.protocol_label for result in results if result.ood}
    best = tables["best_other"].rename(columns={"best_other": "other"})
    return best[(best["detector"] == "tri-info") & best["protocol_label"].isin(ood)][GAP_COLUMNS]


def main(run_dir: str) -> None:
    tables = build_tables(run_dir).tables
    results = read_results(run_dir)
    every_cell, rollouts = cells_frame(results), rollouts_frame(run_dir, results)
    gaps = {name: paired_gaps_table(every_cell, rollouts, pairs)[GAP_COLUMNS]
            for name, pairs in comparison_pairs(signal_cells(every_cell)).items()}
    sections = [
        ("Single metric: GRU against LogReg (AUC)", gru_against_logreg(tables)),
        ("Paired: GRU against LogReg, max-pooled", gaps["GRU against LogReg"]),
        ("Triplet against all eight (AUC)", triplet_against_all_eight(tables)),
        ("Paired: triplet against all eight", gaps["triplet against all eight"]),
        ("W sweep of the triplet (AUC)", parameter_sweep(tables, "window")),
        ("Paired: each W against the default W", gaps["W against the default W"]),
        ("k sweep of the triplet (AUC)", parameter_sweep(tables, "k")),
        ("Paired: each k against the default k", gaps["k against the default k"]),
        ("Default detectors by protocol kind (AUC)", detectors_by_protocol_kind(every_cell)),
        ("Paired: tri-info against the best other detector, out of distribution", transfer_gaps(tables, results)),
    ]
    for title, frame in sections:
        print(f"### {title}\n\n{_markdown(frame) if not frame.empty else '(not in this run)'}\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
