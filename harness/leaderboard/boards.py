"""``failbench publish BOARD BOARD ... --out leaderboards/NAME``: one leaderboard from several published ones.

A benchmark too large for one run is split into suites, each run and published on its own (its protocols,
including those that cross sources, inside it). Merging reads only the published folders, never the runs:
each board's ``leaderboard.json`` (every report table, the plugin sections' tables, the header) and
``report/pooled_scores.parquet`` (every test rollout's max-pooled score). The per-protocol tables are the
boards' own, side by side; the ranking per protocol kind is computed again over the pooled scores of every
board, so a kind that several suites hold is ranked over all of its protocols with one interval; the AUC
table's share of tied pairs is computed again from them too. Protocol labels must be unique across the boards
(a clash is an error naming both). Figures are copied; where two boards drew a figure of the same name (a
confusion matrix of one detector, say), each copy takes its board's name (``confusion_var.v2-panda.png``).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

import harness
from harness.atomic import atomic_write_text
from harness.errors import FailbenchError
from harness.report import POOLED_FILE, Report, slug, write_tables
from harness.report.sections import ReportTable
from harness.report.tables import ranking_table, with_tied_pairs

BOARD_FILE = "leaderboard.json"


class BoardError(FailbenchError, ValueError):
    """A published board that cannot be merged; the message names the folder and what is missing."""


@dataclass(frozen=True)
class PublishedBoard:
    """What a published folder holds for a merge: its header, tables, sections, pooled scores and figures."""

    path: Path
    header: dict[str, Any]
    tables: dict[str, pd.DataFrame]
    sections: dict[str, list[ReportTable]]
    pooled: pd.DataFrame
    figures: list[Path]

    @property
    def name(self) -> str:
        return str(self.header.get("name") or self.path.name)

    @property
    def protocols(self) -> set[str]:
        return set(self.tables["auc"]["protocol_label"]) if "auc" in self.tables else set()


def is_board(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a published leaderboard folder (it holds ``leaderboard.json``)."""
    return (Path(path) / BOARD_FILE).is_file()


def read_board(path: str | os.PathLike[str]) -> PublishedBoard:
    """A published board, checked: it must have been published with the tables' columns, the sections and the
    pooled scores (failbench 0.x boards published before these existed must be published again from their run)."""
    path = Path(path)
    if not is_board(path):
        raise BoardError(f"{path}: not a published leaderboard (no {BOARD_FILE}); publish a run there first")
    try:
        saved = json.loads((path / BOARD_FILE).read_text())
    except json.JSONDecodeError as error:
        raise BoardError(f"{path / BOARD_FILE}: not valid JSON ({error})") from error
    missing = [key for key in ("tables", "columns", "sections") if key not in saved]
    pooled_path = path / "report" / POOLED_FILE
    if missing or not pooled_path.is_file():
        what = ", ".join([*missing, *([] if pooled_path.is_file() else [f"report/{POOLED_FILE}"])])
        raise BoardError(f"{path}: the board lacks {what}, which a merge needs; it was published by an older "
                         f"failbench: run `failbench publish` on its run again")
    tables = {name: pd.DataFrame(records, columns=saved["columns"].get(name))
              for name, records in saved["tables"].items()}
    sections = {section: [ReportTable(entry["name"], entry["title"], tables[entry["name"]], entry["note"],
                                      None if entry["board"] is None else pd.DataFrame(entry["board"]))
                          for entry in entries]
                for section, entries in saved["sections"].items()}
    header = {key: value for key, value in saved.items() if key not in ("tables", "columns", "sections")}
    return PublishedBoard(path, header, tables, sections, pd.read_parquet(pooled_path),
                          sorted((path / "report").glob("*.png")))


def merge_boards(boards: Sequence[PublishedBoard], *, name: str, notes: str = "",
                 today: dt.date | None = None) -> tuple[Report, dict[str, Any]]:
    """The merged report (tables side by side, the ranking recomputed over every board's pooled scores) and its
    header. Figures are not part of it: :func:`write_merged_report` copies them."""
    if len(boards) < 1:
        raise BoardError("name at least one published board to merge")
    _check_protocols(boards)
    names = list(dict.fromkeys(name for board in boards for name in board.tables))
    tables = {table: _concat([board.tables[table] for board in boards if table in board.tables])
              for table in names}
    pooled = _concat([board.pooled for board in boards])
    tables["ranking"] = ranking_table(pooled)
    if "auc" in tables:  # boards published before the column have none: every board's pooled scores give it
        tables["auc"] = with_tied_pairs(tables["auc"], pooled)
    report = Report(tables, None, sections=_merged_sections(boards, tables), pooled=pooled)
    header = {"name": name, "version": harness.__version__, "config_hash": _combined_hash(boards),
              "date": (today or dt.date.today()).isoformat(),
              "matrix": " + ".join(str(board.header.get("matrix") or board.name) for board in boards),
              "stores": {f"{board.name}/{store}": fingerprint for board in boards
                         for store, fingerprint in board.header.get("stores", {}).items()},
              "packages": _merged_versions([board.header.get("packages", {}) for board in boards]),
              "plugins": _merged_versions([board.header.get("plugins", {}) for board in boards]), "notes": notes,
              "suites": [{key: board.header.get(key) for key in ("name", "version", "config_hash", "date", "matrix")}
                         for board in boards]}
    return report, header


def _check_protocols(boards: Sequence[PublishedBoard]) -> None:
    seen: dict[str, str] = {}
    for board in boards:
        for protocol in sorted(board.protocols):
            if protocol in seen:
                raise BoardError(f"protocol {protocol!r} is in both {seen[protocol]} and {board.path}; a merged "
                                 f"board needs unique protocol names (rename one in its suite's matrix)")
            seen[protocol] = str(board.path)


def _concat(frames: list[pd.DataFrame]) -> pd.DataFrame:
    kept = [frame for frame in frames if not frame.empty]
    if not kept:
        return frames[0].iloc[0:0] if frames else pd.DataFrame()
    return pd.concat(kept, ignore_index=True)


def _merged_sections(boards: Sequence[PublishedBoard], tables: dict[str, pd.DataFrame]
                     ) -> dict[str, list[ReportTable]]:
    """Each plugin section's tables over every board that has them: long tables from the merged ``tables``, board
    layouts side by side; the title and note of the first board that has the table."""
    out: dict[str, list[ReportTable]] = {}
    for board in boards:
        for section, contributed in board.sections.items():
            merged = {table.name: table for table in out.get(section, [])}
            for table in contributed:
                earlier = merged.get(table.name)
                layouts = [t.board for t in (earlier, table) if t is not None and t.board is not None]
                merged[table.name] = ReportTable(table.name, (earlier or table).title, tables[table.name],
                                                 (earlier or table).note, _concat(layouts) if layouts else None)
            out[section] = list(merged.values())
    return out


def write_merged_report(folder: Path, report: Report, boards: Sequence[PublishedBoard]) -> None:
    """The merged tables as CSV, the pooled scores, every board's figures (renamed where two share a name) and
    an ``index.json`` naming the boards merged."""
    folder.mkdir(parents=True)
    write_tables(report, folder)
    counts: dict[str, int] = {}
    for board in boards:
        for figure in board.figures:
            counts[figure.name] = counts.get(figure.name, 0) + 1
    for board in boards:
        for figure in board.figures:
            target = figure.name if counts[figure.name] == 1 else f"{figure.stem}.{slug(board.name)}.png"
            shutil.copy2(figure, folder / target)
            report.files["png"].append(target)
    atomic_write_text(folder / "index.json", json.dumps(
        {"merged": [str(board.path) for board in boards], "files": report.files}, indent=1))


def _combined_hash(boards: Sequence[PublishedBoard]) -> str:
    text = "|".join(str(board.header.get("config_hash", "")) for board in boards)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _merged_versions(versions: Sequence[dict[str, Any]]) -> dict[str, str]:
    """Each package's version over the boards: one version, or the different ones joined by " / "."""
    found: dict[str, list[str]] = {}
    for board_versions in versions:
        for package, version in board_versions.items():
            found.setdefault(package, [])
            if str(version) not in found[package]:
                found[package].append(str(version))
    return {package: " / ".join(values) for package, values in sorted(found.items())}
