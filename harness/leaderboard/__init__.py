"""``failbench publish RUN_DIR --out leaderboards/NAME``: a run's leaderboard as Markdown, CSV, JSON and HTML.

The published folder is self-contained and citable::

    NAME/README.md         the leaderboard in Markdown (the ranking, AUC, BA per α, native rules, n/a cells,
                           modes, latency, the Tri-Info ablations and sweeps, the notes last)
    NAME/leaderboard.csv   the AUC table (mean, std, seeds per detector and protocol)
    NAME/leaderboard.json  every table as records (and its columns), the plugin sections' tables, with the
                           version, config hash, date and store hashes
    NAME/report/           the report's CSVs and PNGs (``failbench report``), and every test rollout's
                           max-pooled score (``pooled_scores.parquet``)
    NAME/index.html        the static site; detectors/*.html and protocols/*.html, one page each

Pages use only relative links and inline CSS, so they open from ``file://``
with no network.

A publish replaces all of these at once (:data:`PUBLISHED`): the board is written into a staging folder, the
entries of the folder that publish does not write (e.g. ``dashboards/``, drawn by ``failbench dashboard``)
are copied into it, and it then takes the folder's place. A detector or protocol that an earlier publish
showed and this run does not leaves no stale page behind, and a publish that fails leaves the old board.

``failbench publish BOARD BOARD ... --out leaderboards/NAME`` (:func:`merge`) writes the same folder from
published boards instead of a run: one leaderboard over suites that were run and published apart.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

import harness
from harness.atomic import atomic_directory, atomic_write_text
from harness.leaderboard import site
from harness.leaderboard.views import Views, build_views
from harness.report import Report, write_report

__all__ = ["PUBLISHED", "Published", "merge", "publish"]

#: The entries of a board folder that ``publish`` writes; every other entry is kept as it is.
PUBLISHED = ("README.md", "leaderboard.csv", "leaderboard.json", "index.html", "report", "detectors", "protocols")


@dataclass(frozen=True)
class Published:
    out: Path
    pages: list[Path]
    views: Views


def publish(run_dir: str | os.PathLike[str], out: str | os.PathLike[str], *, name: str | None = None,
            notes: str | os.PathLike[str] | None = None, store_figures: bool = True,
            today: dt.date | None = None) -> Published:
    """Write the leaderboard of ``run_dir`` into ``out``, replacing what an earlier publish wrote there.

    ``notes`` is a Markdown file (how the data was made, the commands, a discussion of the results) placed
    last, under "Notes", in ``README.md`` and ``index.html`` (the ranked table comes first); it is kept with
    the published tables because an earlier publish's README.md is overwritten.
    """
    out = Path(out)
    notes_text = Path(notes).read_text() if notes is not None else ""
    with atomic_directory(out) as staging:
        views = _write_board(run_dir, staging, name or out.name, notes_text, store_figures, today)
        keep_unpublished_entries(out, staging)
        pages = [out / page.relative_to(staging) for page in site.write_site(staging, views)]
    return Published(out, pages, views)


def merge(boards: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *, name: str | None = None,
          notes: str | os.PathLike[str] | None = None, today: dt.date | None = None) -> Published:
    """Write one leaderboard into ``out`` from the published boards in ``boards``
    (:mod:`harness.leaderboard.boards`: their tables side by side, the ranking per protocol kind recomputed over
    all of them); it replaces an earlier publish there as :func:`publish` does."""
    from harness.leaderboard.boards import merge_boards, read_board, write_merged_report

    out = Path(out)
    read = [read_board(board) for board in boards]
    notes_text = Path(notes).read_text() if notes is not None else ""
    report, header = merge_boards(read, name=name or out.name, notes=notes_text, today=today)
    with atomic_directory(out) as staging:
        write_merged_report(staging / "report", report, read)
        views = write_board_files(staging, report, header)
        keep_unpublished_entries(out, staging)
        pages = [out / page.relative_to(staging) for page in site.write_site(staging, views)]
    return Published(out, pages, views)


def _write_board(run_dir: str | os.PathLike[str], out: Path, name: str, notes_text: str, store_figures: bool,
                 today: dt.date | None) -> Views:
    report = write_report(run_dir, out / "report", store_figures=store_figures)
    header = {"name": name, "version": harness.__version__,
              "config_hash": report.manifest.hash, "date": (today or dt.date.today()).isoformat(),
              "matrix": report.manifest.matrix.get("name", ""), "stores": report.manifest.stores,
              "packages": report.manifest.versions, "plugins": _plugins(report.tables["plugins"]),
              "notes": notes_text}
    return write_board_files(out, report, header)


def write_board_files(out: Path, report: Report, header: dict[str, Any]) -> Views:
    """``README.md``, ``leaderboard.csv`` and ``leaderboard.json`` of a board in ``out`` from its report and header;
    the JSON holds every table as records and each plugin section's tables (name, title, note, board layout),
    so that boards can be merged (:mod:`harness.leaderboard.boards`)."""
    views = build_views(report, header)
    atomic_write_text(out / "README.md", views.markdown())
    atomic_write_text(out / "leaderboard.csv", report.tables["auc"].to_csv(index=False))
    sections = {section: [{"name": table.name, "title": table.title, "note": table.note,
                           "board": None if table.board is None else _records(table.board)} for table in contributed]
                for section, contributed in report.sections.items()}
    atomic_write_text(out / "leaderboard.json", json.dumps(
        {**header, "tables": {key: _records(table) for key, table in report.tables.items()},
         "columns": {key: [str(column) for column in table.columns] for key, table in report.tables.items()},
         "sections": sections}, indent=1, default=str))
    return views


def _plugins(table: pd.DataFrame) -> dict[str, str]:
    """The plugin distributions behind the board, with their versions: what a citation of it names."""
    known = table.dropna(subset=["distribution"])
    return dict(sorted(zip(known["distribution"], known["version"])))


def keep_unpublished_entries(out: Path, staging: Path) -> None:
    """Copy the entries of an existing board folder that publish does not write into the staging folder."""
    if not out.is_dir():
        return
    for entry in out.iterdir():
        if entry.name in PUBLISHED:
            continue
        if entry.is_dir():
            shutil.copytree(entry, staging / entry.name, symlinks=True)
        else:
            shutil.copy2(entry, staging / entry.name, follow_symlinks=False)


def _records(table: pd.DataFrame) -> list[dict[str, Any]]:
    return json.loads(table.to_json(orient="records"))
