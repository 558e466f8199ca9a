"""A run directory as tables: one row per finished cell and α, and one row per scored test rollout.

Everything the report and the leaderboard show is computed from these two
frames, so a table and the figure drawn from it always agree.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

import pandas as pd

from harness.eval.metrics import PROGRESS_POINTS
from harness.results import CellResult
from harness.rundir import scores_path

#: The columns every row of :func:`cells_frame` has (besides ``ba@<progress>``).
CELL_COLUMNS = ("cell", "protocol", "protocol_label", "kind", "ood", "detector", "detector_id", "seed", "rule",
                "alpha", "auc", "auc_per_step", "tpr", "tnr", "balanced_accuracy", "detection_time",
                "test_successes", "quiet_successes", "params", "first_scored_step", "floor", "floor_match",
                "reference", "score_per_step_us", "monitor_step_us", "fit_s", "score_s", "cell_s")
#: The alarm rules a cell reports, with the result key holding each one's per-α metrics. ``fcp`` is the
#: headline rule (the band variant of functional CP), ``fcp-pointwise`` the paper's pointwise rule.
RULES = {"fcp": "metrics", "fcp-pointwise": "metrics_pointwise", "native": "native"}
RULE_NAMES = {"fcp": "functional CP (band)", "fcp-pointwise": "functional CP, pointwise (the paper's rule)",
              "native": "native rule"}
BA_COLUMNS = tuple(f"ba@{point}" for point in PROGRESS_POINTS)


def cells_frame(results: list[CellResult]) -> pd.DataFrame:
    """One row per ``ok`` cell, α and rule (:data:`RULES`: the functional CP every detector gets, band and
    pointwise, and the detector's ``native`` rule). ``params`` holds the cell's resolved detector parameters
    (a dict, read by plugins' report sections), ``floor_match`` the parameters its floor must share,
    ``reference`` the role of a reference detector (ceiling or floor; None for the others)."""
    rows = []
    for result in results:
        if not result.ok:
            continue
        common = {name: getattr(result, name) for name in ("cell", "protocol", "protocol_label", "kind", "ood",
                                                           "detector", "detector_id", "seed", "first_scored_step",
                                                           "floor", "reference")}
        common |= {"params": result.resolved_params, "floor_match": tuple(result.floor_match),
                   **{name: result.timings.get(name) for name in ("score_per_step_us", "monitor_step_us", "fit_s",
                                                                   "score_s", "cell_s")}}
        for rule, key in RULES.items():
            for alpha, values in (getattr(result, key) or {}).items():
                curve = {f"ba@{point}": value for point, value in values["ba_vs_progress"].items()}
                check = values.get("calibration", {})
                successes = check.get("successes")
                rows.append({**common, "rule": rule, "alpha": float(alpha), "auc": values.get("auc"),
                             "auc_per_step": values.get("auc_per_step"), "test_successes": successes,
                             "quiet_successes": round(check["tnr"] * successes) if successes else None,
                             **{name: values[name] for name in ("tpr", "tnr", "balanced_accuracy", "detection_time")},
                             **curve})
    return pd.DataFrame(rows, columns=[*CELL_COLUMNS, *BA_COLUMNS])


#: The status row of a cell left in the run folder that the run's matrix no longer plans.
UNPLANNED = "not in matrix"


def status_frame(results: Sequence[CellResult], unplanned: Sequence[CellResult] = ()) -> pd.DataFrame:
    """Every cell with its status and, for ``n/a`` and ``error``, the reason; then each cell of the folder
    that the run's matrix no longer plans, which no other table reads, so that none is dropped unsaid."""
    rows = [(r, r.status.value, r.reason or "") for r in results]
    rows += [(r, UNPLANNED, f"cell {r.cell} ({r.status.value}) is left in the run folder, but the run's matrix "
                            f"no longer plans it; no table reads it") for r in unplanned]
    return pd.DataFrame([{"protocol": r.protocol_label, "detector": r.detector, "seed": r.seed, "status": status,
                          "reason": reason} for r, status, reason in rows],
                        columns=["protocol", "detector", "seed", "status", "reason"])


PLUGIN_COLUMNS = ["detector", "detector_id", "distribution", "version", "code", "summary", "params"]


def plugins_frame(results: list[CellResult]) -> pd.DataFrame:
    """Per detector label, the plugin that produced its cells: distribution, version and code hash
    (:mod:`harness.provenance`), the plugin's summary and the parameters the matrix set; cells run before
    failbench recorded these show none."""
    rows = {(r.detector, r.detector_id): {
        "detector": r.detector, "detector_id": r.detector_id, **r.provenance.get("plugin", {}),
        "summary": r.summary, "params": json.dumps(r.params, sort_keys=True, default=str)}
        for r in results}
    return pd.DataFrame(sorted(rows.values(), key=lambda row: row["detector"]), columns=PLUGIN_COLUMNS)


def rollouts_frame(run_dir: str | os.PathLike[str], results: list[CellResult]) -> pd.DataFrame:
    """One row per scored test rollout of every ``ok`` cell, with the cell's protocol, detector and seed."""
    frames = []
    for result in results:
        path = scores_path(run_dir, result.cell)
        if not result.ok or not path.exists():
            continue
        table = pd.read_parquet(path)
        frames.append(table.assign(cell=result.cell, protocol=result.protocol, detector=result.detector,
                                   detector_id=result.detector_id, seed=result.seed))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
