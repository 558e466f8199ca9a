"""One detector's AUC and fitting time in two runs of the same protocols and seeds, side by side and paired.

    .venv/bin/python benchmarks/suites/compare_runs.py BEFORE_RUN AFTER_RUN [DETECTOR [BEFORE_DETECTOR]]
    (DETECTOR default: tri-info; BEFORE_DETECTOR default: DETECTOR)

For a change that should not move a detector's results (a faster fit, say), or to measure how far it moves
them: per protocol, the mean max-pooled AUC over seeds before and after, the paired gap (after − before)
with the paired, stratified bootstrap 95% interval over the test rollouts both runs scored, matched by
seed, and its verdict (:func:`harness.report.tables.paired_gaps_table`), and the mean fitting time of a
cell. With BEFORE_DETECTOR the "before" cells are another detector's (a changed detector in a new run
against its floor in the published one, say). Prints Markdown.
"""

from __future__ import annotations

import sys

import pandas as pd

from harness.report.frame import cells_frame, rollouts_frame
from harness.report.tables import paired_gaps_table
from harness.rundir import read_results


def _run(run_dir: str, detector: str, tag: str) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The detector's cells, scored rollouts and fitting times in one run, its label and cell ids tagged."""
    results = [r for r in read_results(run_dir) if r.ok and r.detector == detector]
    if not results:
        raise SystemExit(f"{run_dir}: no finished cell of detector {detector!r}")
    label = f"{detector} ({tag})"
    cells = cells_frame(results).assign(detector=label)
    cells["cell"] = tag + ":" + cells["cell"]
    rollouts = rollouts_frame(run_dir, results).assign(detector=label)
    rollouts["cell"] = tag + ":" + rollouts["cell"]
    fit = pd.DataFrame({"protocol_label": [r.protocol_label for r in results],
                        f"fit_s {tag}": [r.timings.get("fit_s") for r in results]})
    return cells, rollouts, fit


def compare(before: str, after: str, detector: str = "tri-info", before_detector: str | None = None) -> pd.DataFrame:
    """Per protocol: AUC before and after, the paired gap and its interval and verdict, and mean fit seconds;
    the "before" cells are ``before_detector``'s (default: ``detector``'s)."""
    before_detector = before_detector or detector
    runs = [_run(before, before_detector, "before"), _run(after, detector, "after")]
    cells = pd.concat([run[0] for run in runs], ignore_index=True)
    rollouts = pd.concat([run[1] for run in runs], ignore_index=True)
    gaps = paired_gaps_table(cells, rollouts, [(f"{detector} (after)", f"{before_detector} (before)")])
    gaps = gaps.rename(columns={"auc": "auc_after", "other_auc": "auc_before"})
    fits = [run[2].groupby("protocol_label").mean() for run in runs]
    table = gaps.set_index("protocol_label")[["auc_before", "auc_after", "gap", "gap_low", "gap_high", "n",
                                              "verdict"]]
    return table.join(fits[0]).join(fits[1])


def main(argv: list[str]) -> None:
    if len(argv) not in (2, 3, 4):
        raise SystemExit(__doc__)
    print(compare(*argv).round(3).to_markdown())


if __name__ == "__main__":
    main(sys.argv[1:])
