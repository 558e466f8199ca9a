"""``failbench dashboard``: one rollout as a detector saw it, and a gallery of several.

For a scored test rollout of a run: the detector's normalised signals (the
three Tri-Info signals, or whatever its GRUs read), the fused P(failure)
against the functional-CP threshold θ(t) at one α, the first alarm and the
diagnosed mode, and the injected mode and onset where the episode has one.
Everything is read from the run directory; nothing is refitted.
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from harness.atomic import atomic_write_text
from harness.detect.conformal import FunctionalCP, progress_of
from harness.errors import FailbenchError
from harness.plots import pyplot, save_figure
from harness.results import CellResult
from harness.rundir import read_results, scores_path


class DashboardError(FailbenchError, ValueError):
    """The requested episode, detector or α is not in the run; the message lists what is."""


@dataclass(frozen=True)
class EpisodeView:
    """One test rollout of one cell: everything a dashboard panel draws."""

    episode_id: str
    protocol: str
    detector: str
    seed: int
    alpha: float
    label: int
    scores: np.ndarray
    threshold: np.ndarray
    signals: np.ndarray | None
    signal_names: list[str]
    alarm_step: int | None
    diagnosed_mode: str | None
    failure_mode: str | None
    failure_onset: int | None

    @property
    def outcome(self) -> str:
        return "failure" if self.label else "success"

    def title(self) -> str:
        """Two lines: the episode and its outcome; the alarm, the diagnosis and any injected mode with its onset."""
        alarm = f"alarm @ {self.alarm_step}" if self.alarm_step is not None else "no alarm"
        diagnosed = f", diagnosed {self.diagnosed_mode}" if self.diagnosed_mode else ""
        injected = (f", injected {self.failure_mode} @ {self.failure_onset}"
                    if self.failure_mode not in (None, "none") else "")
        return f"{self.episode_id} ({self.outcome})\n{alarm}{diagnosed}{injected}"

    def facts(self) -> dict[str, Any]:
        return {"episode": self.episode_id, "protocol": self.protocol, "detector": self.detector, "seed": self.seed,
                "α": self.alpha, "outcome": self.outcome,
                "first alarm (step)": self.alarm_step, "diagnosed mode": self.diagnosed_mode,
                "injected mode": self.failure_mode, "injected onset (step)": self.failure_onset}


def _pick_cell(results: list[CellResult], detector: str | None, protocol: str | None,
               seed: int | None) -> CellResult:
    candidates = [r for r in results if r.ok and (detector is None or r.detector == detector)
                  and (protocol is None or r.protocol == protocol) and (seed is None or r.seed == seed)]
    if not candidates:
        known = sorted({r.slot for r in results if r.ok})
        raise DashboardError(f"no finished cell matches detector={detector!r} protocol={protocol!r} seed={seed!r}; "
                             f"finished (protocol, detector, seed): {known[:12]}{' ...' if len(known) > 12 else ''}")
    # A detector with signals (and a diagnosis) shows the most; prefer it when the detector is left open.
    return sorted(candidates, key=lambda r: (r.signal_names is None, *r.slot))[0]


def episode_view(run_dir: str | os.PathLike[str], episode_id: str | None = None, *, detector: str | None = None,
                 protocol: str | None = None, seed: int | None = None, alpha: float | None = None,
                 rows: pd.DataFrame | None = None, cell: CellResult | None = None) -> EpisodeView:
    """The view of ``episode_id`` (default: the cell's first test episode) in the matching cell."""
    if cell is None:
        cell = _pick_cell(read_results(run_dir), detector, protocol, seed)
    if rows is None:
        rows = pd.read_parquet(scores_path(run_dir, cell.cell))
    if episode_id is None:
        episode_id = str(rows["episode_id"].iloc[0])
    match = rows[rows["episode_id"] == episode_id]
    if match.empty:
        raise DashboardError(f"episode {episode_id!r} is not a test episode of cell {cell.protocol} / "
                             f"{cell.detector} / seed {cell.seed}; its test episodes include "
                             f"{rows['episode_id'].head(5).tolist()}")
    row = match.iloc[0]
    calibrated = [a for a in cell.alphas if str(a) in cell.thresholds]
    alpha = float(calibrated[0]) if alpha is None and calibrated else alpha
    if str(alpha) not in cell.thresholds:
        raise DashboardError(f"α={alpha} was not calibrated in this run; choose from {cell.alphas}")
    cp = FunctionalCP.from_state(cell.thresholds[str(alpha)])
    scored = int(row["scored_length"])
    scores = np.asarray(row["scores"], dtype=np.float64)
    threshold = np.full(len(scores), np.nan)
    threshold[:scored] = cp.threshold(progress_of(scored))
    signals = None if row["signals"] is None else np.stack([np.asarray(step) for step in row["signals"]])
    return EpisodeView(episode_id, cell.protocol_label, cell.detector, cell.seed, alpha, int(row["label"]),
                       scores, threshold, signals, cell.signal_names or [], cp.alarm_step(scores[:scored]),
                       row["diagnosed_mode"], row["failure_mode"],
                       None if pd.isna(row["failure_onset"]) else int(row["failure_onset"]))


def _draw(view: EpisodeView, axes_signals: Any, axes_score: Any) -> None:
    steps = np.arange(len(view.scores))
    if view.signals is not None:
        for q, name in enumerate(view.signal_names):
            axes_signals.plot(steps, view.signals[:, q], linewidth=1.1, label=name)
        axes_signals.legend(fontsize=7, loc="upper left")
    axes_signals.set_ylabel("signal (z)")
    axes_score.plot(steps, view.scores, color="black", linewidth=1.3, label="P(failure)")
    axes_score.plot(steps, view.threshold, color="tab:orange", linestyle="--", label=f"θ(t), α={view.alpha:g}")
    for axis in (axes_signals, axes_score):
        if view.alarm_step is not None:
            axis.axvline(view.alarm_step, color="tab:red", linewidth=1.2)
        if view.failure_onset is not None:
            axis.axvline(view.failure_onset, color="tab:purple", linestyle=":", linewidth=1.2)
    axes_score.set_xlabel("step")
    axes_score.set_ylabel("score")
    axes_score.legend(fontsize=7, loc="upper left")
    axes_signals.set_title(view.title(), fontsize=9)


def write_dashboard(view: EpisodeView, out: str | os.PathLike[str]) -> tuple[Path, Path]:
    """A PNG of the rollout and an HTML page showing it with its facts."""
    out = Path(out)
    plt = pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True)
    _draw(view, top, bottom)
    figure.tight_layout()
    stem = _stem(view)
    png = save_figure(figure, out / f"{stem}.png")
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in view.facts().items())
    page = atomic_write_text(out / f"{stem}.html", f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
                             f"<title>{html.escape(view.episode_id)}</title></head><body>"
                             f"<h1>{html.escape(view.episode_id)}</h1><table>{rows}</table>"
                             f"<img src='{html.escape(png.name)}' alt='dashboard'></body></html>")
    return png, page


def write_gallery(run_dir: str | os.PathLike[str], out: str | os.PathLike[str], *, count: int = 6,
                  detector: str | None = None, protocol: str | None = None, seed: int | None = None,
                  alpha: float | None = None, sample_seed: int = 0) -> tuple[Path, Path]:
    """A grid of ``count`` test rollouts of one cell (half failures where there are enough), PNG and HTML."""
    cell = _pick_cell(read_results(run_dir), detector, protocol, seed)
    rows = pd.read_parquet(scores_path(run_dir, cell.cell))
    rng = np.random.default_rng(sample_seed)
    failures, successes = rows[rows["label"] == 1], rows[rows["label"] == 0]
    take_failures = min(len(failures), max(count - len(successes), (count + 1) // 2))
    chosen = [*rng.permutation(failures["episode_id"].to_numpy())[:take_failures],
              *rng.permutation(successes["episode_id"].to_numpy())[:count - take_failures]]
    views = [episode_view(run_dir, str(e), alpha=alpha, rows=rows, cell=cell) for e in chosen]
    plt = pyplot()
    columns = min(3, max(1, len(views)))
    lines = (len(views) + columns - 1) // columns
    figure, axes = plt.subplots(2 * lines, columns, figsize=(5.2 * columns, 4.2 * lines), squeeze=False)
    for index, view in enumerate(views):
        line, column = divmod(index, columns)
        _draw(view, axes[2 * line][column], axes[2 * line + 1][column])
    for index in range(len(views), lines * columns):
        line, column = divmod(index, columns)
        axes[2 * line][column].axis("off")
        axes[2 * line + 1][column].axis("off")
    figure.tight_layout()
    out = Path(out)
    png = save_figure(figure, out / "gallery.png")
    facts = pd.DataFrame([v.facts() for v in views]).to_html(index=False, border=0, na_rep="–")
    page = atomic_write_text(out / "gallery.html", "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
                             "<title>gallery</title></head><body><h1>Gallery: "
                             f"{html.escape(cell.protocol_label)} / {html.escape(cell.detector)} / seed "
                             f"{cell.seed}</h1>{facts}<img src='gallery.png' alt='gallery'></body></html>")
    atomic_write_text(out / "gallery.json", json.dumps([v.facts() for v in views], indent=1, default=str))
    return png, page


def _stem(view: EpisodeView) -> str:
    from harness.report import slug

    return slug(f"{view.episode_id}_{view.detector}_{view.protocol}_s{view.seed}")
