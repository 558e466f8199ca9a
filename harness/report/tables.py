"""The report's tables, each a pandas DataFrame computed from the cells and rollouts frames.

Numbers are means over seeds with their standard deviation (``*_mean``,
``*_std``, ``n`` seeds); :func:`mean_std_pivot` turns a long table into the
"0.81 ± 0.03" layout the Markdown and HTML show. AUC does not depend on α or
on the rule, so the AUC tables read each cell once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from harness.detect.diagnosis import MODES
from harness.info.metrics import METRICS, TRIPLET
from harness.report.frame import BA_COLUMNS

TRI_INFO_PREFIX = "tri-info"


def one_row_per_cell(cells: pd.DataFrame) -> pd.DataFrame:
    """One row per cell (its headline functional-CP rows; AUC and the cell's fields do not depend on α)."""
    return cells[cells["rule"] == "fcp"].drop_duplicates("cell")


def _mean_std(frame: pd.DataFrame, by: Sequence[str], value: str) -> pd.DataFrame:
    grouped = frame.groupby(list(by), sort=True, dropna=False)[value]
    out = grouped.agg(["mean", "std", "count"]).reset_index()
    return out.rename(columns={"mean": f"{value}_mean", "std": f"{value}_std", "count": "n"})


def mean_std_pivot(table: pd.DataFrame, index: str | list[str], columns: str | list[str], value: str,
                   digits: int = 2) -> pd.DataFrame:
    """A wide table of "mean ± std" strings (just the mean for one seed)."""
    def cell(row: pd.Series) -> str:
        mean, std = row[f"{value}_mean"], row[f"{value}_std"]
        if pd.isna(mean):
            return "–"
        return f"{mean:.{digits}f}" if pd.isna(std) else f"{mean:.{digits}f} ± {std:.{digits}f}"

    text = table.assign(_text=table.apply(cell, axis=1))
    return text.pivot_table(index=index, columns=columns, values="_text", aggfunc="first").fillna("–")


def auc_table(cells: pd.DataFrame) -> pd.DataFrame:
    """AUC (max-pooled score) per detector and protocol."""
    return _mean_std(one_row_per_cell(cells), ["detector", "protocol_label"], "auc")


def alpha_table(cells: pd.DataFrame) -> pd.DataFrame:
    """First-alarm TPR, TNR, BA and detection time per protocol, detector, rule and α."""
    keys = ["protocol_label", "detector", "rule", "alpha"]
    grouped = cells.groupby(keys, sort=True)[["tpr", "tnr", "balanced_accuracy", "detection_time"]]
    return grouped.mean().reset_index().merge(cells.groupby(keys).size().rename("n").reset_index(), on=keys)


def ba_curve_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Balanced accuracy at each progress point (long format) per protocol, detector, rule and α."""
    long = cells.melt(id_vars=["protocol_label", "detector", "rule", "alpha", "seed"], value_vars=list(BA_COLUMNS),
                      var_name="progress", value_name="ba")
    long["progress"] = long["progress"].str.removeprefix("ba@").astype(float)
    return _mean_std(long, ["protocol_label", "detector", "rule", "alpha", "progress"], "ba")


def sensitivity_table(cells: pd.DataFrame, parameter: str) -> pd.DataFrame:
    """AUC against ``parameter`` (``window`` or ``k``) for each detector id, metric set and protocol that varies it.

    The other of the two is held at its most common value in the line (a W sweep at the default k and a
    k sweep at the default W can share the default cell); cells of another metric set (a single-metric
    ablation of the same detector) are lines of their own.
    """
    other = {"window": "k", "k": "window"}[parameter]
    per_cell = one_row_per_cell(cells).dropna(subset=[parameter]).assign(metrics=lambda f: f["metrics"].fillna(""))
    keys = ["detector_id", "metrics", "protocol_label"]
    held = per_cell[other].isna() | (per_cell[other] == per_cell.groupby(keys)[other].transform(_mode))
    per_cell = per_cell[held]
    varied = per_cell.groupby(keys)[parameter].transform("nunique") > 1
    table = _mean_std(per_cell[varied], [*keys, parameter], "auc")
    return table.astype({parameter: int})


def _mode(values: pd.Series) -> float:
    counts = values.value_counts()
    return counts.index[0] if len(counts) else np.nan


def _setting(ood: pd.Series) -> pd.Series:
    return ood.map({False: "ID", True: "OOD"})


def logreg_vs_gru_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Single-metric AUC of a logistic regression against the GRU pipeline, ID and OOD, on both AUCs.

    ``measure`` is ``max-pooled`` (each rollout's largest score, the leaderboard's AUC) or ``per-step`` (all
    scored rollout-steps, the paper's metric for its LogReg figures), so the two models are compared on the
    same metric, both ways.
    """
    per_cell = one_row_per_cell(cells).dropna(subset=["metrics"])
    single = per_cell[~per_cell["metrics"].str.contains(",")]
    model = single["detector_id"].map(lambda d: "LogReg" if d == "logreg" else
                                      "GRU" if d.startswith(TRI_INFO_PREFIX) else None)
    single = single.assign(model=model, setting=_setting(single["ood"])).dropna(subset=["model"])
    long = pd.concat([single.assign(measure="max-pooled"),
                      single.assign(measure="per-step", auc=single["auc_per_step"])], ignore_index=True)
    return _mean_std(long, ["metrics", "model", "measure", "setting"], "auc").rename(columns={"metrics": "metric"})


def calibration_table(cells: pd.DataFrame, rule: str = "fcp") -> pd.DataFrame:
    """The calibration check: TNR on test successes against the 1 − α the threshold promises, per cell group.

    Per protocol, detector and α: the mean TNR over seeds, and the exact (Clopper–Pearson) 95% interval of
    the TNR pooled over the seeds' test successes (a seed's test set is its own split, so the pool counts
    each seed's successes once). ``short`` flags groups whose interval lies wholly below 1 − α.
    """
    from harness.eval import calibration_check

    rows = cells[(cells["rule"] == rule) & cells["test_successes"].notna()]
    out = []
    for (protocol, detector, alpha), group in rows.groupby(["protocol_label", "detector", "alpha"], sort=True):
        successes, quiet = int(group["test_successes"].sum()), int(group["quiet_successes"].sum())
        check = calibration_check(np.r_[np.full(quiet, np.nan), np.zeros(successes - quiet)], np.zeros(successes),
                                  float(alpha))
        out.append({"protocol_label": protocol, "detector": detector, "alpha": alpha, "target_tnr": 1 - alpha,
                    "tnr_mean": float(group["tnr"].mean()), "tnr_pooled": check.tnr, "tnr_low": check.low,
                    "tnr_high": check.high, "test_successes": successes, "n": len(group), "short": check.short})
    return pd.DataFrame(out, columns=["protocol_label", "detector", "alpha", "target_tnr", "tnr_mean", "tnr_pooled",
                                      "tnr_low", "tnr_high", "test_successes", "n", "short"])


def floor_table(cells: pd.DataFrame, rollouts: pd.DataFrame) -> pd.DataFrame:
    """Each detector with a declared sanity floor against that floor, per protocol: the AUC gap and its interval.

    The floor is found among the cells by detector id and metric set, run under the same protocol and seed,
    so both scored the same test rollouts on the same signals; the gap (mean over seeds of AUC − floor AUC,
    max-pooled) carries a paired, stratified bootstrap 95% interval (:func:`harness.eval.paired_auc_gap`).
    ``verdict`` is ``below`` only where the interval lies wholly below 0, ``above`` where wholly above, else
    ``indistinguishable``; ``below_floor`` is ``verdict == "below"``. Point estimates alone would flag noise:
    on ~30 test rollouts two equally good detectors differ by about ±0.1.
    """
    from harness.eval import max_pooled, paired_auc_gap

    columns = ["protocol_label", "detector", "floor", "auc", "floor_auc", "gap", "gap_low", "gap_high", "n",
               "rollouts", "verdict", "below_floor"]
    per_cell = one_row_per_cell(cells)
    declared = per_cell.dropna(subset=["floor"])
    if declared.empty or rollouts.empty:
        return pd.DataFrame(columns=columns)
    pooled = rollouts.assign(pooled=[max_pooled([np.asarray(scores, dtype=np.float64)[:length]])[0]
                                     for scores, length in zip(rollouts["scores"], rollouts["scored_length"])])
    by_cell = {cell: frame.set_index("episode_id") for cell, frame in pooled.groupby("cell")}
    out = []
    for (protocol, detector, floor), group in declared.groupby(["protocol_label", "detector", "floor"]):
        floors = _floor_cells(per_cell, protocol, floor, group["metrics"].iloc[0])
        floor_cell = dict(zip(floors["seed"], floors["cell"]))
        pairs = [(by_cell[cell], by_cell[floor_cell[seed]]) for cell, seed in zip(group["cell"], group["seed"])
                 if seed in floor_cell and cell in by_cell and floor_cell[seed] in by_cell]
        if not pairs:
            continue
        groups = []
        for mine, theirs in pairs:
            shared = mine.index.intersection(theirs.index)
            groups.append((mine.loc[shared, "pooled"].to_numpy(), theirs.loc[shared, "pooled"].to_numpy(),
                           mine.loc[shared, "label"].to_numpy()))
        gap = paired_auc_gap(groups)
        seeds = [seed for seed in group["seed"] if seed in floor_cell]
        out.append({"protocol_label": protocol, "detector": detector, "floor": floor,
                    "auc": float(group[group["seed"].isin(seeds)]["auc"].mean()),
                    "floor_auc": float(floors[floors["seed"].isin(seeds)]["auc"].mean()), "gap": gap.gap,
                    "gap_low": gap.low, "gap_high": gap.high, "n": len(pairs), "rollouts": gap.rollouts,
                    "verdict": gap.verdict, "below_floor": gap.verdict == "below"})
    return pd.DataFrame(out, columns=columns)


def _floor_cells(per_cell: pd.DataFrame, protocol: str, floor: str, metrics: str | None) -> pd.DataFrame:
    """The floor's cells under ``protocol`` on the same metric set, its default-labelled entry last per seed.

    A single-metric variant is judged against a floor on that metric, never against the triplet's floor; a
    variant with no such floor in the run gets no row. Where the matrix holds several entries of the floor
    with those metrics, the one labelled by the floor's own id (its defaults) wins.
    """
    unlisted = metrics is None or pd.isna(metrics)
    same_metrics = per_cell["metrics"].isna() if unlisted else per_cell["metrics"] == metrics
    floors = per_cell[(per_cell["protocol_label"] == protocol) & (per_cell["detector_id"] == floor) & same_metrics]
    return floors.assign(default=floors["detector"] == floor).sort_values("default", kind="stable")


def scoring_start_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per detector: the first step it scores (NaN, "no opinion", before), smallest and largest over its cells."""
    per_cell = one_row_per_cell(cells)
    grouped = per_cell.groupby("detector")["first_scored_step"]
    return grouped.agg(first_scored_step="min", latest_first_scored_step="max").reset_index()


def metric_group(metrics: str) -> str:
    """The ablation row a metric set belongs to."""
    names = metrics.split(",")
    if tuple(names) == TRIPLET:
        return "triplet"
    if sorted(names) == sorted(METRICS):
        return "all eight"
    return {1: "single", 2: "pair"}.get(len(names), f"{len(names)} metrics")


def ablation_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Tri-Info AUC by metric set (triplet, pairs, singles, all eight), ID and OOD.

    Only cells at the protocol's most common W and k count, so W and k sweeps do not blur the triplet's row,
    and only protocols where more than one metric set ran, so every row averages the same protocols.
    """
    per_cell = one_row_per_cell(cells)
    tri = per_cell[per_cell["detector_id"].str.startswith(TRI_INFO_PREFIX)].dropna(subset=["metrics"])
    for parameter in ("window", "k"):
        tri = tri[tri[parameter] == tri.groupby("protocol_label")[parameter].transform(_mode)]
    tri = tri[tri.groupby("protocol_label")["metrics"].transform("nunique") > 1]
    tri = tri.assign(group=tri["metrics"].map(metric_group), setting=_setting(tri["ood"]))
    return _mean_std(tri, ["group", "metrics", "setting"], "auc")


def latency_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per detector id and window: the median cost per step of one online monitor update and of batch scoring (µs).

    The monitor cost is one inference in a control loop (empty for detectors without a streaming monitor).
    """
    per_cell = one_row_per_cell(cells).assign(window=lambda f: f["window"].fillna(-1).astype(int))
    grouped = per_cell.groupby(["detector_id", "window"])
    out = grouped.agg(monitor_us_median=("monitor_step_us", "median"), batch_us_median=("score_per_step_us", "median"),
                      n=("cell", "count")).reset_index()
    out["window"] = out["window"].map(lambda w: "–" if w < 0 else str(w))
    return out


def _attributed(rollouts: pd.DataFrame) -> pd.DataFrame:
    if rollouts.empty or "diagnosed_mode" not in rollouts:
        return pd.DataFrame(columns=["detector", "failure_mode", "diagnosed_mode"])
    mask = rollouts["diagnosed_mode"].notna() & rollouts["failure_mode"].notna() & (rollouts["label"] == 1)
    return rollouts[mask]


def attribution_confusion(rollouts: pd.DataFrame) -> pd.DataFrame:
    """Counts of (detector, injected mode, diagnosed mode) over failed test rollouts with an injected mode."""
    attributed = _attributed(rollouts)
    counts = attributed.groupby(["detector", "failure_mode", "diagnosed_mode"]).size().rename("count")
    return counts.reset_index()


def attribution_accuracy(rollouts: pd.DataFrame) -> pd.DataFrame:
    """Per detector: the share of failures whose diagnosed mode is the injected one.

    Scored over injected modes the diagnosis can name (freeze, drift, phantom_grasp); ``n_other`` counts
    the failures injected with other modes (drop, knock, sensor corruption), shown in the confusion matrix.
    """
    attributed = _attributed(rollouts)
    nameable = attributed["failure_mode"].isin([mode for mode in MODES if mode != "unknown"])
    rows = []
    for detector, group in attributed.groupby("detector"):
        scored = group[nameable.loc[group.index]]
        rows.append({"detector": detector, "accuracy": float((scored["failure_mode"] == scored["diagnosed_mode"]
                                                               ).mean()) if len(scored) else np.nan,
                     "n": len(scored), "n_other": int(len(group) - len(scored))})
    return pd.DataFrame(rows, columns=["detector", "accuracy", "n", "n_other"])


def lead_time_table(rollouts: pd.DataFrame) -> pd.DataFrame:
    """Per detector: first-alarm step minus injected onset over failed rollouts with an onset (steps).

    Negative values are alarms before the onset. ``detected`` is the share of those failures with an alarm.
    """
    if rollouts.empty:
        return pd.DataFrame(columns=["detector", "n", "detected", "delay_median", "delay_mean", "before_onset"])
    failed = rollouts[(rollouts["label"] == 1) & rollouts["failure_onset"].notna()]
    rows = []
    for detector, group in failed.groupby("detector"):
        fired = group[group["alarm_step"].notna()]
        delay = (fired["alarm_step"] - fired["failure_onset"]).astype(float)
        rows.append({"detector": detector, "n": len(group), "detected": len(fired) / len(group),
                     "delay_median": float(delay.median()) if len(delay) else np.nan,
                     "delay_mean": float(delay.mean()) if len(delay) else np.nan,
                     "before_onset": float((delay < 0).mean()) if len(delay) else np.nan})
    return pd.DataFrame(rows, columns=["detector", "n", "detected", "delay_median", "delay_mean", "before_onset"])
