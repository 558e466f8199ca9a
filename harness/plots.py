"""Figures people would rather look at than read: metric correlations and signal traces by outcome.

Uses matplotlib's Agg backend, so it works headless; every function writes a PNG and returns its path.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_metric_correlation(matrix: np.ndarray, metrics: Sequence[str], path: str | os.PathLike[str],
                            title: str = "Pooled Pearson correlation of the metrics") -> Path:
    """A heatmap of a metric correlation matrix, annotated with the coefficients."""
    plt = pyplot()
    figure, axes = plt.subplots(figsize=(1.0 + 0.75 * len(metrics), 0.6 + 0.7 * len(metrics)))
    image = axes.imshow(matrix, vmin=-1, vmax=1, cmap="RdBu_r")
    axes.set_xticks(range(len(metrics)), metrics, rotation=45, ha="right")
    axes.set_yticks(range(len(metrics)), metrics)
    for i in range(len(metrics)):
        for j in range(len(metrics)):
            axes.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=8,
                      color="white" if abs(matrix[i, j]) > 0.6 else "black")
    figure.colorbar(image, ax=axes, shrink=0.8)
    axes.set_title(title, fontsize=10)
    figure.tight_layout()
    return save_figure(figure, path)


def plot_signal_traces(signals: Sequence[np.ndarray], labels: np.ndarray, metrics: Sequence[str],
                       path: str | os.PathLike[str], grid: int = 50) -> Path:
    """Mean ± std of each scaled metric over normalised time, successes against failures.

    ``signals`` holds one (T, m) array per rollout; ``labels`` are failure labels (1 = failed). Unscored
    (NaN) steps are left out, so the curves begin where the metrics are defined.
    """
    plt = pyplot()
    progress = np.linspace(0, 1, grid)
    resampled = np.stack([np.stack([np.interp(progress, np.linspace(0, 1, len(s)), s[:, q])
                                    for q in range(s.shape[1])], axis=1) for s in signals])
    figure, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 2.8), squeeze=False)
    for q, (metric, axis) in enumerate(zip(metrics, axes[0])):
        for label, colour, name in ((0, "tab:blue", "success"), (1, "tab:red", "failure")):
            group = resampled[labels == label, :, q]
            if len(group) == 0:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # grid points no rollout scores stay NaN
                mean, std = np.nanmean(group, axis=0), np.nanstd(group, axis=0)
            axis.plot(progress, mean, color=colour, label=f"{name} (n={len(group)})")
            axis.fill_between(progress, mean - std, mean + std, color=colour, alpha=0.15)
        axis.set_title(metric, fontsize=10)
        axis.set_xlabel("normalised time")
    axes[0][0].set_ylabel("scaled value")
    axes[0][0].legend(fontsize=8)
    figure.tight_layout()
    return save_figure(figure, path)


def save_figure(figure, path: str | os.PathLike[str]) -> Path:
    """Write ``figure`` as a PNG atomically (parents created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    figure.savefig(tmp, dpi=110)
    os.replace(tmp, path)
    pyplot().close(figure)
    return path
