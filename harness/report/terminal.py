"""Numbers where the user is: the tables that ``failbench run`` and ``failbench report`` print.

Missing values print as ``–``, as in the HTML leaderboard. Labels are escaped, so a swept variant such as
``var[window=20]`` prints whole rather than as rich markup.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import pandas as pd
from rich.markup import escape
from rich.table import Table

from harness.results import CellResult

MISSING = "–"


def cells_table(results: Sequence[CellResult]) -> Table:
    """One row per cell that ran: protocol, detector, seed, status and the test AUC with its 95% interval
    (the rollout bootstrap of :func:`harness.eval.evaluate`), or the reason a cell has no AUC."""
    table = Table(title="cells run", title_justify="left")
    for column in ("protocol", "detector", "seed", "status", "AUC [95%]"):
        table.add_column(column, justify="right" if column in ("seed", "AUC [95%]") else "left")
    for result in sorted(results, key=lambda r: r.slot):
        table.add_row(*map(escape, (result.protocol, result.detector, str(result.seed), result.status.value,
                                    _auc_text(result))))
    return table


def _auc_text(result: CellResult) -> str:
    if not result.ok:
        return _shorten((result.reason or "").strip().splitlines()[:1] or [MISSING])
    metrics = next(iter(result.metrics.values()), None)
    if metrics is None:
        return MISSING
    low, high = metrics.get("auc_ci", (math.nan, math.nan))
    return f"{number(metrics['auc'])} [{number(low)}, {number(high)}]"


def first_errors(errored: Sequence[CellResult], run_dir: Any) -> str:
    """The first errored cell of each kind of error (the exception's type), with how many cells share it, the
    stage that raised it and the result file holding its traceback."""
    from harness.rundir import RESULT_FILE, cell_dir

    kinds: dict[str, list[CellResult]] = {}
    for result in errored:
        kinds.setdefault((result.reason or "").split(":", 1)[0] or "error", []).append(result)
    lines = [f"{len(errored)} cell(s) errored ({len(kinds)} kind(s)); the first of each:"]
    for kind, results in kinds.items():
        first = results[0]
        stages = sorted({result.stage or "?" for result in results})
        lines.append(f"  {kind} in {len(results)} cell(s) at the {'/'.join(stages)} stage, e.g. {first.protocol} "
                     f"/ {first.detector} / seed {first.seed}: {(first.reason or '').strip()}")
        lines.append(f"    traceback: {cell_dir(run_dir, first.cell) / RESULT_FILE}")
    return "\n".join(lines)


def _shorten(lines: list[str], width: int = 60) -> str:
    text = lines[0]
    return text if len(text) <= width else text[:width - 1] + "…"


def number(value: Any, digits: int = 3) -> str:
    """A table cell: a float to ``digits`` places, ``–`` for a missing value."""
    if value is None or isinstance(value, float) and math.isnan(value):
        return MISSING
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def frame_table(frame: pd.DataFrame, title: str) -> Table:
    """A report table (a pandas frame) for the terminal, numbers right-aligned."""
    table = Table(title=title, title_justify="left")
    for column in frame.columns:
        numeric = pd.api.types.is_numeric_dtype(frame[column])
        table.add_column(str(column), justify="right" if numeric else "left")
    for row in frame.itertuples(index=False):
        table.add_row(*(escape(number(value)) for value in row))
    return table


def headline_tables(tables: dict[str, pd.DataFrame]) -> list[Table]:
    """What ``failbench report`` prints: the AUC per protocol and detector, each declared floor against its
    detector, and the calibration checks that fall short of 1 − α; a table with no rows is left out."""
    auc = tables["auc"].rename(columns={"protocol_label": "protocol"})
    if auc["reference"].isna().all():
        auc = auc.drop(columns=["reference"])
    floor = tables["floor"].rename(columns={"protocol_label": "protocol"})
    short = tables["calibration"].rename(columns={"protocol_label": "protocol"})
    short = short[short["short"].astype(bool)].drop(columns=["short"])
    chosen = [(auc, "AUC (max-pooled), mean over seeds"),
              (floor.drop(columns=["n"], errors="ignore"), "detectors against their declared floor (paired 95% "
                                                            "interval of the AUC gap)"),
              (short, "calibration checks short of 1 − α (TNR interval wholly below)")]
    return [frame_table(frame, title) for frame, title in chosen if not frame.empty]
