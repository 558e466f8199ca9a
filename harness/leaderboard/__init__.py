"""``failbench publish RUN_DIR --out leaderboards/NAME``: a run's leaderboard as Markdown, CSV, JSON and HTML.

The published folder is self-contained and citable::

    NAME/README.md         the leaderboard in Markdown (the notes, AUC, BA per α, native rules, n/a cells,
                           modes, latency, the Tri-Info ablations and sweeps)
    NAME/leaderboard.csv   the AUC table (mean, std, seeds per detector and protocol)
    NAME/leaderboard.json  every table as records, with the version, config hash, date and store hashes
    NAME/report/           the report's CSVs and PNGs (``failbench report``)
    NAME/index.html        the static site; detectors/*.html and protocols/*.html, one page each

Pages use only relative links and inline CSS, so they open from ``file://``
with no network.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

import harness
from harness.atomic import atomic_write_text
from harness.leaderboard import site
from harness.leaderboard.views import Views, build_views
from harness.report import write_report

__all__ = ["Published", "publish"]


@dataclass(frozen=True)
class Published:
    out: Path
    pages: list[Path]
    views: Views


def publish(run_dir: str | os.PathLike[str], out: str | os.PathLike[str], *, name: str | None = None,
            notes: str | os.PathLike[str] | None = None, correlation: bool = True,
            today: dt.date | None = None) -> Published:
    """Write the leaderboard of ``run_dir`` into ``out`` (replacing what an earlier publish wrote there).

    ``notes`` is a Markdown file (how the data was made, the commands, a discussion of the results) placed
    under the title of ``README.md`` and of ``index.html``; it is kept with the published tables because an
    earlier publish's README.md is overwritten.
    """
    out = Path(out)
    notes_text = Path(notes).read_text() if notes is not None else ""
    report = write_report(run_dir, out / "report", correlation=correlation)
    header = {"name": name or out.name, "version": harness.__version__,
              "config_hash": report.manifest.get("hash", ""), "date": (today or dt.date.today()).isoformat(),
              "matrix": report.manifest["matrix"].get("name", ""), "stores": report.manifest.get("stores", {}),
              "packages": report.manifest.get("versions", {}), "notes": notes_text}
    views = build_views(report, header)
    atomic_write_text(out / "README.md", views.markdown())
    atomic_write_text(out / "leaderboard.csv", report.tables["auc"].to_csv(index=False))
    atomic_write_text(out / "leaderboard.json", json.dumps(
        {**header, "tables": {key: _records(table) for key, table in report.tables.items()}}, indent=1,
        default=str))
    pages = site.write_site(out, views)
    return Published(out, pages, views)


def _records(table: pd.DataFrame) -> list[dict[str, Any]]:
    return json.loads(table.to_json(orient="records"))
