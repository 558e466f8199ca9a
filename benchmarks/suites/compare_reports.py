"""Detectors' AUC and calibration in two reports (or published boards) of the same protocols, side by side.

    .venv/bin/python benchmarks/suites/compare_reports.py BEFORE AFTER [DETECTOR ...] [--alphas 0.1 0.2]

BEFORE and AFTER are report folders (``failbench report``'s output, or a published board's ``report/``).
To compare a board with the one it replaced, extract the earlier one from git first, e.g.
``git archive REV leaderboards/v1/report | tar -x -C /tmp/before``. Prints Markdown: per detector (default:
every detector both hold) and protocol, the mean AUC before and after, and the TNR on test successes under the
headline rule at each α before and after. Unlike ``compare_runs.py`` nothing is paired: the two reports may
score different rollouts (a regenerated store, say), so the gaps carry no interval.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

HEADLINE_RULE = "fcp"


def _tables(report: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A report's AUC means and headline-rule TNRs, one row per (detector, protocol) and (.., α)."""
    for name in ("auc.csv", "alpha.csv"):
        if not (report / name).is_file():
            raise SystemExit(f"{report}: no {name}; name a report folder (a run's report/ or a board's report/)")
    auc = pd.read_csv(report / "auc.csv")[["detector", "protocol_label", "auc_mean"]]
    alpha = pd.read_csv(report / "alpha.csv")
    return auc, alpha[alpha["rule"] == HEADLINE_RULE][["detector", "protocol_label", "alpha", "tnr"]]


def compare(before: Path, after: Path, detectors: list[str] | None = None,
            alphas: tuple[float, ...] = (0.1, 0.2)) -> pd.DataFrame:
    """One row per detector and protocol both reports hold: AUC and each α's TNR, before and after."""
    auc_before, tnr_before = _tables(before)
    auc_after, tnr_after = _tables(after)
    keys = ["detector", "protocol_label"]
    table = auc_before.merge(auc_after, on=keys, suffixes=("_before", "_after"))
    for alpha in alphas:
        for tag, tnr in (("before", tnr_before), ("after", tnr_after)):
            at = tnr[tnr["alpha"].round(6) == round(alpha, 6)].drop(columns="alpha")
            table = table.merge(at.rename(columns={"tnr": f"tnr{alpha:g}_{tag}"}), on=keys, how="left")
    if detectors:
        missing = sorted(set(detectors) - set(table["detector"]))
        if missing:
            raise SystemExit(f"not in both reports: {missing}; both hold {sorted(set(table['detector']))}")
        table = table[table["detector"].isin(detectors)]
        table = table.assign(_order=table["detector"].map({d: i for i, d in enumerate(detectors)}))
        table = table.sort_values(["_order", "protocol_label"]).drop(columns="_order")
    else:
        table = table.sort_values(keys)
    return table.rename(columns={"auc_mean_before": "auc_before", "auc_mean_after": "auc_after"}
                        ).reset_index(drop=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("detectors", nargs="*")
    parser.add_argument("--alphas", type=float, nargs="+", default=[0.1, 0.2])
    args = parser.parse_args(argv)
    print(compare(args.before, args.after, args.detectors or None, tuple(args.alphas)).round(3).to_markdown(
        index=False))


if __name__ == "__main__":
    main()
