"""Report sections contributed by plugins: a detector family's own tables and figures, through a hook.

The core report (:mod:`harness.report.tables`) holds what every detector gets: AUC, α, BA curves,
calibration, floors, first scored step, cost, mode attribution. Anything specific to one family (Tri-Info's
metric-set ablation and W/k sweeps, its metric correlations per store) is a :class:`ReportSection` that the
family's plugin registers::

    # the plugin module
    @hookimpl
    def failbench_register_report_sections():
        return [PluginSpec("my-study", "my_package.report:MyStudy")]

    # my_package/report.py
    class MyStudy(ReportSection):
        detectors = ("my-detector*",)          # fnmatch patterns of the detector ids whose cells it reads

        def tables(self, run: RunTables) -> list[ReportTable]:
            mine = run.cells_of(self.detectors)
            ...

A section is built only when one of its ``detectors`` has a finished (``ok``) cell in the run, so a matrix
without the family writes none of its files. Its tables are written as CSV beside the core ones (an empty
table is listed under ``files["empty"]``), its figures as PNG, and a leaderboard shows each table (its
``board`` layout where given) under its title on the main page.
"""

from __future__ import annotations

import abc
import fnmatch
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pandas as pd

from harness.results import RunManifest

Progress = Callable[[Iterable[Any], str], Iterable[Any]]


def no_progress(items: Iterable[Any], description: str) -> Iterable[Any]:
    """The default :data:`Progress`: the items, no bar."""
    return items


@dataclass(frozen=True)
class RunTables:
    """What a section reads: the run's frames (:mod:`harness.report.frame`) and where it may draw.

    ``cells`` has one row per ok cell, α and rule, with the cell's ``params`` (its resolved detector
    parameters, a dict); ``rollouts`` one row per scored test rollout. ``read_stores`` says whether figures
    that read the stores' episodes (slow) are wanted; ``store_paths`` names each store of the matrix.
    """

    run_dir: Path
    manifest: RunManifest
    cells: pd.DataFrame
    rollouts: pd.DataFrame
    store_paths: dict[str, Path]
    read_stores: bool = True
    seed: int = 0
    progress: Progress = no_progress

    def cells_of(self, patterns: Iterable[str]) -> pd.DataFrame:
        """The cell rows whose detector id matches one of the fnmatch ``patterns``."""
        patterns = tuple(patterns)
        mask = self.cells["detector_id"].map(lambda d: any(fnmatch.fnmatchcase(d, p) for p in patterns))
        return self.cells[mask.astype(bool)] if len(self.cells) else self.cells


@dataclass(frozen=True)
class ReportTable:
    """One table of a section: ``name`` is its CSV's file name (unique in the report), ``table`` the long
    form written there, ``board`` the layout a leaderboard shows (default: ``table``)."""

    name: str
    title: str
    table: pd.DataFrame
    note: str = ""
    board: pd.DataFrame | None = None

    def shown(self) -> pd.DataFrame:
        """What a leaderboard page shows."""
        return self.table if self.board is None else self.board


class ReportSection(abc.ABC):
    """A plugin's part of ``failbench report`` (see the module notes)."""

    #: fnmatch patterns of the detector ids whose cells the section reads; it is built only when one ran.
    detectors: ClassVar[tuple[str, ...]] = ()

    @abc.abstractmethod
    def tables(self, run: RunTables) -> list[ReportTable]:
        """The section's tables, computed from the run's frames."""

    def figures(self, run: RunTables, tables: list[ReportTable], out: Path) -> list[Path]:
        """PNG files drawn into ``out`` from the section's tables (or the stores, when ``run.read_stores``).
        Default: none."""
        return []

    def applies(self, run: RunTables) -> bool:
        """Whether one of :attr:`detectors` has an ok cell in the run."""
        return not run.cells_of(self.detectors).empty
