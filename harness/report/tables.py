"""The report's tables, each a pandas DataFrame computed from the cells and rollouts frames.

These are the tables every detector gets; a detector family's own tables come from its plugin's report
section (:mod:`harness.report.sections`).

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
from harness.report.frame import BA_COLUMNS


def one_row_per_cell(cells: pd.DataFrame) -> pd.DataFrame:
    """One row per cell (its headline functional-CP rows; AUC and the cell's fields do not depend on α)."""
    return cells[cells["rule"] == "fcp"].drop_duplicates("cell")


def mean_std(frame: pd.DataFrame, by: Sequence[str], value: str) -> pd.DataFrame:
    """``value``'s mean, standard deviation and count (``n``) per group of ``by``."""
    grouped = frame.groupby(list(by), sort=True, dropna=False)[value]
    out = grouped.agg(["mean", "std", "count"]).reset_index()
    return out.rename(columns={"mean": f"{value}_mean", "std": f"{value}_std", "count": "n"})


def mean_std_pivot(table: pd.DataFrame, index: str | list[str], columns: str | list[str], value: str,
                   digits: int = 2, interval: tuple[str, str] | None = None) -> pd.DataFrame:
    """A wide table of "mean ± std" strings (just the mean for one seed), followed by "[low, high]" from the
    ``interval`` columns where they are given and defined."""
    def cell(row: pd.Series) -> str:
        mean, std = row[f"{value}_mean"], row[f"{value}_std"]
        if pd.isna(mean):
            return "–"
        text = f"{mean:.{digits}f}" if pd.isna(std) else f"{mean:.{digits}f} ± {std:.{digits}f}"
        if interval is not None and not (pd.isna(row[interval[0]]) or pd.isna(row[interval[1]])):
            text += f" [{row[interval[0]]:.{digits}f}, {row[interval[1]]:.{digits}f}]"
        return text

    text = table.assign(_text=table.apply(cell, axis=1))
    return text.pivot_table(index=index, columns=columns, values="_text", aggfunc="first").fillna("–")


#: The columns of :func:`pooled_scores`: one row per test rollout of every ok cell.
POOLED_COLUMNS = ["cell", "protocol_label", "kind", "detector", "reference", "variant", "seed", "episode_id",
                  "label", "pooled"]


def variant_labels(cells: pd.DataFrame) -> pd.Series:
    """Per cell, whether its label is a variant: a labelled row (an ablation, a swept value) of a detector
    that the run also holds at its own id and defaults. A detector run only under labels is its own row."""
    at_defaults = set(cells.loc[cells["detector"] == cells["detector_id"], "detector_id"])
    return (cells["detector"] != cells["detector_id"]) & cells["detector_id"].isin(at_defaults)


def pooled_scores(cells: pd.DataFrame, rollouts: pd.DataFrame) -> pd.DataFrame:
    """Every ok cell's test rollouts with their max-pooled score (``pooled``) and label, beside the cell's
    protocol, kind, detector, reference role, whether it is a variant (:func:`variant_labels`) and seed:
    what the AUCs, their intervals and the ranking are computed from. A published board keeps it
    (``report/pooled_scores.parquet``) so that boards can be merged and ranked together without their runs."""
    per_cell = one_row_per_cell(cells)
    if per_cell.empty or rollouts.empty:
        return pd.DataFrame(columns=POOLED_COLUMNS)
    meta = per_cell.assign(variant=variant_labels(per_cell))[["cell", "protocol_label", "kind", "detector",
                                                              "reference", "variant", "seed"]]
    frames = [frame.reset_index()[["episode_id", "label", "pooled"]].assign(cell=cell)
              for cell, frame in _pooled_by_cell(rollouts).items()]
    return pd.concat(frames, ignore_index=True).merge(meta, on="cell")[POOLED_COLUMNS]


def auc_table(cells: pd.DataFrame, pooled: pd.DataFrame) -> pd.DataFrame:
    """AUC (max-pooled score) per detector and protocol: mean and std over seeds, with each reference detector's
    role (``reference``: ceiling or floor; empty for the detectors a board ranks), ``auc_low``/``auc_high``,
    the stratified bootstrap 95% interval of the mean over seeds (:func:`harness.eval.pooled_auc`, resampling
    every seed's test rollouts; ``pooled`` is :func:`pooled_scores`), and ``tied_pairs``
    (:func:`with_tied_pairs`)."""
    table = mean_std(one_row_per_cell(cells), ["detector", "protocol_label", "reference"], "auc")
    intervals = _pooled_intervals(pooled, ["detector", "protocol_label"]).drop(columns="auc_pooled")
    return with_tied_pairs(table.merge(intervals, on=["detector", "protocol_label"], how="left"), pooled)


#: From this share of tied failure–success pairs on, an AUC says more about ties than about ranking, and the
#: leaderboard marks it (≡): half of what the AUC averages is then the ½ that a tie counts.
TIED_PAIRS_MARK = 0.5


def with_tied_pairs(auc: pd.DataFrame, pooled: pd.DataFrame) -> pd.DataFrame:
    """``auc`` (one row per detector and protocol) with ``tied_pairs``: the mean over the row's cells of the share
    of failure–success test pairs whose max-pooled scores are equal (a NaN score ties with a NaN score).

    AUC counts a tied pair as ½, so a detector that gives (nearly) every test rollout one score has an AUC near
    0.5 that means "no opinion", not "ranks at chance"; its narrow interval does not say which. A chance
    detector's share is near 0; one at or above :data:`TIED_PAIRS_MARK` is marked. Computed from the pooled
    scores alone, so a board merged from published ones computes it again for every protocol."""
    keys = ["detector", "protocol_label"]
    per_cell = [{**dict(zip(keys, group)), "tied_pairs": _tied_pair_share(cell["pooled"].to_numpy(),
                                                                         cell["label"].to_numpy())}
                for (*group, _), cell in pooled.groupby([*keys, "cell"])]
    frame = pd.DataFrame(per_cell, columns=[*keys, "tied_pairs"]).groupby(keys, as_index=False)["tied_pairs"].mean()
    return auc.drop(columns="tied_pairs", errors="ignore").merge(frame, on=keys, how="left")


def _tied_pair_share(scores: np.ndarray, labels: np.ndarray) -> float:
    """The share of (failure, success) pairs with equal scores; NaN with one class only."""
    frame = pd.DataFrame({"score": scores, "failure": labels.astype(bool)})
    failures, successes = int(frame["failure"].sum()), int((~frame["failure"]).sum())
    if failures == 0 or successes == 0:
        return float("nan")
    per_value = frame.groupby("score", dropna=False)["failure"].agg(["sum", "count"])
    tied = (per_value["sum"] * (per_value["count"] - per_value["sum"])).sum()
    return float(tied) / (failures * successes)


RANKING_COLUMNS = ["kind", "rank", "detector", "reference", "auc", "auc_low", "auc_high", "protocols", "cells",
                   "rollouts"]


def ranking_table(pooled: pd.DataFrame) -> pd.DataFrame:
    """The ranking per protocol kind, from :func:`pooled_scores` (of one run, or of several published boards):
    each detector's mean AUC over its cells of that kind (every protocol and seed), with the stratified
    bootstrap 95% interval of that mean, the number of protocols and cells it covers, and its ``rank`` among
    the ranked detectors of the kind (1 = highest mean AUC). The reference detectors (``reference``: ceiling,
    floor) are shown but get no rank. Variants (``variant``: ablation rows and swept values of a detector
    that also runs at its defaults) are left out; the AUC table has them. Only detectors that cover every
    protocol of the kind that the best-covered detector covers are ranked: a mean over fewer protocols (a
    detector that is n/a elsewhere, such as one that needs sampled chunks) is not comparable. Such a detector
    is shown after the ranked ones, without a rank, its ``protocols`` saying how many it covers."""
    if "variant" in pooled:  # boards published before the column rank every label
        pooled = pooled[~pooled["variant"].fillna(False).astype(bool)]
    if pooled.empty:
        return pd.DataFrame(columns=RANKING_COLUMNS)
    table = _pooled_intervals(pooled, ["kind", "detector"]).dropna(subset=["auc_pooled"])
    counts = pooled.groupby(["kind", "detector"]).agg(protocols=("protocol_label", "nunique"),
                                                      cells=("cell", "nunique"),
                                                      reference=("reference", "first")).reset_index()
    table = table.merge(counts, on=["kind", "detector"]).rename(columns={"auc_pooled": "auc"})
    competing = table["reference"].isna()
    full_coverage = table["kind"].map(table[competing].groupby("kind")["protocols"].max())
    ranked = competing & (table["protocols"] == full_coverage)
    table["rank"] = table[ranked].groupby("kind")["auc"].rank(ascending=False, method="min")
    table = table.assign(_order=np.select([ranked, competing], [0, 1], 2)).sort_values(
        ["kind", "_order", "auc"], ascending=[True, True, False])
    return table[RANKING_COLUMNS].reset_index(drop=True).astype({"rank": "Int64"})


def _pooled_intervals(pooled: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per group of ``by``: the mean AUC over the group's cells on their test rollouts (``auc_pooled``), its
    bootstrap interval (``auc_low``, ``auc_high``) and the rollouts behind it."""
    from harness.eval import pooled_auc

    columns = [*by, "auc_pooled", "auc_low", "auc_high", "rollouts"]
    if pooled.empty:
        return pd.DataFrame(columns=columns)
    out = []
    for keys, group in pooled.groupby(by):
        interval = pooled_auc([(cell["pooled"].to_numpy(), cell["label"].to_numpy())
                               for cell in _cells_in_stable_order(group)])
        out.append({**dict(zip(by, keys)), "auc_pooled": interval.auc, "auc_low": interval.low,
                    "auc_high": interval.high, "rollouts": interval.rollouts})
    return pd.DataFrame(out, columns=columns)


def _cells_in_stable_order(frame: pd.DataFrame) -> list[pd.DataFrame]:
    """``frame``'s rows split by cell, in the order of protocol, seed and then cell key.

    The bootstrap draws its resamples group after group from one generator, so the group order decides which
    draws each cell gets. A cell key hashes the code it ran, so ordering by the key alone would move every
    interval by a little whenever a plugin's code changes, with identical scores; protocol and seed don't."""
    return [cell for _, cell in frame.groupby(["protocol_label", "seed", "cell"], sort=True)]


def headroom_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Each detector's AUC as the share of the reference gap it closes, per protocol: (AUC − floor) / (ceiling
    − floor), with the ceiling and floor the cells of the reference detectors (``PluginSpec.reference``) run
    under the same protocol and seed, at their defaults where the matrix holds several.

    ``closed`` is the share computed from the means over the ``n`` seeds where both references ran (a ratio
    of per-seed shares would explode on a seed whose ceiling barely beats chance); it is NaN where the mean
    ceiling does not exceed the mean floor, since there is then no gap to close. 1 means the detector matches
    the ceiling, 0 the floor. ``above_ceiling`` flags a detector whose mean AUC beats the ceiling's: there the
    reference is no ceiling (a small test set, or failures that show in the detector's signal before the
    privileged state), and the row needs explaining before it is published. The reference detectors get no
    row: they are not ranked.
    """
    columns = ["protocol_label", "detector", "auc", "ceiling_auc", "floor_auc", "closed", "above_ceiling", "n"]
    per_cell = one_row_per_cell(cells)
    references = per_cell.dropna(subset=["reference"])
    if references.empty:
        return pd.DataFrame(columns=columns)
    references = references.assign(default=references["detector"] == references["detector_id"]).sort_values(
        "default", kind="stable")
    reference_auc = references.groupby(["protocol_label", "seed", "reference"])["auc"].last().unstack("reference")
    reference_auc = reference_auc.reindex(columns=["ceiling", "floor"]).add_suffix("_auc")
    ranked = per_cell[per_cell["reference"].isna()].join(reference_auc, on=["protocol_label", "seed"])
    ranked = ranked.dropna(subset=["ceiling_auc", "floor_auc"])
    if ranked.empty:
        return pd.DataFrame(columns=columns)
    out = ranked.groupby(["protocol_label", "detector"], sort=True).agg(
        auc=("auc", "mean"), ceiling_auc=("ceiling_auc", "mean"), floor_auc=("floor_auc", "mean"),
        n=("seed", "count")).reset_index()
    gap = out["ceiling_auc"] - out["floor_auc"]
    out["closed"] = ((out["auc"] - out["floor_auc"]) / gap).where(gap > 0)
    out["above_ceiling"] = out["auc"] > out["ceiling_auc"]
    return out[columns]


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
    return mean_std(long, ["protocol_label", "detector", "rule", "alpha", "progress"], "ba")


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
    columns = ["protocol_label", "detector", "floor", "auc", "floor_auc", "gap", "gap_low", "gap_high", "n",
               "rollouts", "verdict", "below_floor"]
    per_cell = one_row_per_cell(cells)
    declared = per_cell.dropna(subset=["floor"])
    if declared.empty or rollouts.empty:
        return pd.DataFrame(columns=columns)
    by_cell = _pooled_by_cell(rollouts)
    out = []
    for (protocol, detector, floor), group in declared.groupby(["protocol_label", "detector", "floor"]):
        floors = _floor_cells(per_cell, protocol, floor, group.iloc[0])
        compared = _paired_comparison(by_cell, group, floors)
        if compared is not None:
            out.append({"protocol_label": protocol, "detector": detector, "floor": floor,
                        **{("floor_auc" if key == "other_auc" else key): value for key, value in compared.items()},
                        "below_floor": compared["verdict"] == "below"})
    return pd.DataFrame(out, columns=columns)


def best_other_table(cells: pd.DataFrame, rollouts: pd.DataFrame) -> pd.DataFrame:
    """Each ranked detector against the best other ranked detector of its protocol: the paired AUC gap.

    The best other is the detector with the highest mean AUC over seeds on that protocol, besides this one,
    the reference detectors (ceiling and floor rows are not ranked) and the variants (:func:`variant_labels`:
    a detector's own ablation rows are not its competitors); so the leader's row is its margin
    over the runner-up, and every other row the distance to the leader. Cells are paired by seed, so both
    scored the same test rollouts; the gap is the mean over seeds of AUC − best-other AUC (max-pooled) with
    a paired, stratified bootstrap 95% interval (:func:`harness.eval.paired_auc_gap`), and ``verdict`` is
    ``above``, ``below`` or ``indistinguishable`` as for the floors: whether a ranking's order is more than
    the test set's noise.
    """
    columns = ["protocol_label", "detector", "best_other", "auc", "other_auc", "gap", "gap_low", "gap_high", "n",
               "rollouts", "verdict"]
    per_cell = one_row_per_cell(cells)
    ranked = per_cell[per_cell["reference"].isna()].dropna(subset=["auc"])
    ranked = ranked[~variant_labels(ranked)]
    if ranked.empty or rollouts.empty:
        return pd.DataFrame(columns=columns)
    by_cell = _pooled_by_cell(rollouts)
    out = []
    for protocol, entries in ranked.groupby("protocol_label"):
        means = entries.groupby("detector")["auc"].mean().sort_index()
        for detector, group in entries.groupby("detector"):
            others = means.drop(detector)
            if others.empty:
                continue
            best = str(others.idxmax())
            compared = _paired_comparison(by_cell, group, entries[entries["detector"] == best])
            if compared is not None:
                out.append({"protocol_label": protocol, "detector": detector, "best_other": best, **compared})
    return pd.DataFrame(out, columns=columns)


def paired_gaps_table(cells: pd.DataFrame, rollouts: pd.DataFrame,
                      pairs: Sequence[tuple[str, str]]) -> pd.DataFrame:
    """The paired AUC gap of detector label ``mine`` against ``theirs`` for each pair, on every protocol where
    both ran: an ablation's comparison (one metric through a GRU against a LogReg, one window against
    another) read with the same paired, stratified bootstrap 95% interval and verdict as
    :func:`best_other_table`, over the test rollouts both scored, matched by seed."""
    columns = ["protocol_label", "detector", "other", "auc", "other_auc", "gap", "gap_low", "gap_high", "n",
               "rollouts", "verdict"]
    per_cell = one_row_per_cell(cells).dropna(subset=["auc"])
    if per_cell.empty or rollouts.empty:
        return pd.DataFrame(columns=columns)
    by_cell = _pooled_by_cell(rollouts)
    out = []
    for mine, theirs in pairs:
        for protocol, entries in per_cell.groupby("protocol_label"):
            compared = _paired_comparison(by_cell, entries[entries["detector"] == mine],
                                          entries[entries["detector"] == theirs])
            if compared is not None:
                out.append({"protocol_label": protocol, "detector": mine, "other": theirs, **compared})
    return pd.DataFrame(out, columns=columns)


def with_pooled(rollouts: pd.DataFrame) -> pd.DataFrame:
    """``rollouts`` with each rollout's max-pooled score in ``pooled`` (kept where already there): a report
    computes it once and passes the frame to every table that pools, instead of each table pooling again."""
    from harness.eval import max_pooled

    if "pooled" in rollouts.columns:
        return rollouts
    return rollouts.assign(pooled=[max_pooled([np.asarray(scores, dtype=np.float64)[:length]])[0]
                                   for scores, length in zip(rollouts["scores"], rollouts["scored_length"])])


def _pooled_by_cell(rollouts: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Each cell's test rollouts (indexed by episode id) with their max-pooled score in ``pooled``."""
    return {cell: frame.set_index("episode_id") for cell, frame in with_pooled(rollouts).groupby("cell")}


def _paired_comparison(by_cell: dict[str, pd.DataFrame], mine: pd.DataFrame,
                       theirs: pd.DataFrame) -> dict[str, object] | None:
    """The paired AUC gap of the cells ``mine`` against ``theirs`` (one row per cell, matched by seed, on the
    test rollouts both scored); None where no seed pairs up. Of several ``theirs`` cells of one seed, the
    last is taken (see :func:`_floor_cells`)."""
    from harness.eval import paired_auc_gap

    mine = mine.sort_values(["seed", "cell"])  # the bootstrap's group order: see _cells_in_stable_order
    other_cell = dict(zip(theirs["seed"], theirs["cell"]))
    pairs = [(by_cell[cell], by_cell[other_cell[seed]]) for cell, seed in zip(mine["cell"], mine["seed"])
             if seed in other_cell and cell in by_cell and other_cell[seed] in by_cell]
    if not pairs:
        return None
    groups = []
    for first, second in pairs:
        shared = first.index.intersection(second.index)
        groups.append((first.loc[shared, "pooled"].to_numpy(), second.loc[shared, "pooled"].to_numpy(),
                       first.loc[shared, "label"].to_numpy()))
    gap = paired_auc_gap(groups)
    seeds = [seed for seed in mine["seed"] if seed in other_cell]
    return {"auc": float(mine[mine["seed"].isin(seeds)]["auc"].mean()),
            "other_auc": float(theirs[theirs["seed"].isin(seeds)]["auc"].mean()), "gap": gap.gap,
            "gap_low": gap.low, "gap_high": gap.high, "n": len(pairs), "rollouts": gap.rollouts,
            "verdict": gap.verdict}


def _floor_cells(per_cell: pd.DataFrame, protocol: str, floor: str, mine: pd.Series) -> pd.DataFrame:
    """The floor's cells under ``protocol`` that agree with the detector's cell ``mine`` on the parameters its
    plugin declares (``floor_match``), the floor's default-labelled entry last per seed.

    Tri-Info declares ``metrics``: a single-metric variant is judged against a floor on that metric, never
    against the triplet's floor, and a variant with no such floor in the run gets no row. Where the matrix
    holds several matching entries of the floor, the one labelled by the floor's own id (its defaults) wins.
    """
    match = mine["floor_match"]
    floors = per_cell[(per_cell["protocol_label"] == protocol) & (per_cell["detector_id"] == floor)]
    agree = floors["params"].map(lambda params: all(_same(params.get(name), mine["params"].get(name))
                                                    for name in match))
    floors = floors[agree.astype(bool)] if len(floors) else floors
    return floors.assign(default=floors["detector"] == floor).sort_values("default", kind="stable")


def _same(a: object, b: object) -> bool:
    """Parameter equality across JSON round trips (a tuple read back as a list)."""
    normalise = (lambda v: list(v) if isinstance(v, tuple) else v)
    return normalise(a) == normalise(b)


def scoring_start_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per detector: the first step it scores (NaN, "no opinion", before), smallest and largest over its cells."""
    per_cell = one_row_per_cell(cells)
    grouped = per_cell.groupby("detector")["first_scored_step"]
    return grouped.agg(first_scored_step="min", latest_first_scored_step="max").reset_index()


def latency_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per detector (label, so each swept variant has its row): the median cost per step of one online monitor
    update and of batch scoring (µs), over its cells.

    The monitor cost is one inference in a control loop (empty for detectors without a streaming monitor).
    """
    grouped = one_row_per_cell(cells).groupby(["detector", "detector_id"])
    return grouped.agg(monitor_us_median=("monitor_step_us", "median"),
                       batch_us_median=("score_per_step_us", "median"), n=("cell", "count")).reset_index()


#: The columns of :func:`compute_table`.
COMPUTE_COLUMNS = ["detector_id", "cells", "fit_s", "score_s", "cell_s", "share"]


def compute_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Where a run's compute goes: per detector id (its variants and sweeps included), the ok cells and the
    seconds they spent fitting, scoring and in all (``cell_s``: every stage of the cell), and ``share``, its
    part of all the cells' time; the costliest first. Cells run before ``cell_s`` was recorded count their
    fit and scoring only."""
    per_cell = one_row_per_cell(cells)
    if per_cell.empty:
        return pd.DataFrame(columns=COMPUTE_COLUMNS)
    seconds = per_cell[["fit_s", "score_s", "cell_s"]].astype(float)  # None where a cell did not record one
    per_cell = per_cell.assign(fit_s=seconds["fit_s"], score_s=seconds["score_s"],
                               cell_s=seconds["cell_s"].fillna(seconds["fit_s"].fillna(0)
                                                               + seconds["score_s"].fillna(0)))
    table = per_cell.groupby("detector_id").agg(cells=("cell", "count"), fit_s=("fit_s", "sum"),
                                                score_s=("score_s", "sum"), cell_s=("cell_s", "sum"))
    table["share"] = table["cell_s"] / table["cell_s"].sum()
    return table.sort_values("cell_s", ascending=False).reset_index()[COMPUTE_COLUMNS]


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


#: The columns of :func:`mode_auc_table`.
MODE_AUC_COLUMNS = ["protocol_label", "detector", "reference", "failure_mode", "auc", "auc_low", "auc_high",
                    "failures", "successes", "cells"]
#: How :func:`mode_auc_table` names the failures that no injection caused.
NATURAL = "natural"


def mode_auc_table(cells: pd.DataFrame, rollouts: pd.DataFrame) -> pd.DataFrame:
    """AUC per failure mode: each mode's test failures against every test success of the protocol (max-pooled
    scores), per detector and protocol, as the mean over seeds with the stratified bootstrap 95% interval of
    :func:`harness.eval.pooled_auc`; failures that no injection caused are ``natural``. ``failures`` and
    ``successes`` count the rollouts over the seeds.

    It says which failures a detector sees: a ceiling on privileged state, say, can miss failures that show
    in the actions first, and a detector can be strong on injected modes and at chance on natural ones."""
    from harness.eval import pooled_auc

    per_cell = one_row_per_cell(cells)
    if per_cell.empty or rollouts.empty:
        return pd.DataFrame(columns=MODE_AUC_COLUMNS)
    frames = []
    for cell, frame in _pooled_by_cell(rollouts).items():
        mode = frame["failure_mode"].where(frame["failure_mode"].notna() & (frame["failure_mode"] != "none"),
                                           NATURAL)
        frames.append(frame.assign(cell=cell, mode=mode)[["cell", "label", "mode", "pooled"]])
    scored = pd.concat(frames, ignore_index=True).merge(
        per_cell[["cell", "protocol_label", "detector", "reference", "seed"]], on="cell")
    rows = []
    for (protocol, detector), group in scored.groupby(["protocol_label", "detector"], sort=True):
        successes = group[group["label"] == 0]
        for mode in sorted(set(group.loc[group["label"] == 1, "mode"])):
            chosen = pd.concat([successes, group[(group["label"] == 1) & (group["mode"] == mode)]])
            interval = pooled_auc([(cell["pooled"].to_numpy(), cell["label"].to_numpy())
                                   for cell in _cells_in_stable_order(chosen)])
            rows.append({"protocol_label": protocol, "detector": detector, "reference": group["reference"].iloc[0],
                         "failure_mode": mode, "auc": interval.auc, "auc_low": interval.low,
                         "auc_high": interval.high, "failures": int((chosen["label"] == 1).sum()),
                         "successes": len(successes), "cells": interval.groups})
    return pd.DataFrame(rows, columns=MODE_AUC_COLUMNS)
