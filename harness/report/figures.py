"""The report's figures, drawn from its tables (matplotlib, Agg backend); each function returns the PNG path."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from harness.plots import pyplot, save_figure


def plot_ba_curves(curves: pd.DataFrame, protocol: str, path: str | os.PathLike[str]) -> Path:
    """BA versus progress for one protocol under the functional CP: one panel per α, one line per detector."""
    plt = pyplot()
    table = curves[(curves["protocol_label"] == protocol) & (curves["rule"] == "fcp")]
    alphas = sorted(table["alpha"].unique())
    figure, axes = plt.subplots(1, len(alphas), figsize=(4.2 * len(alphas), 3.4), squeeze=False, sharey=True)
    for alpha, axis in zip(alphas, axes[0]):
        for detector, line in table[table["alpha"] == alpha].groupby("detector"):
            axis.plot(line["progress"], line["ba_mean"], marker="o", markersize=3, label=detector)
            if line["ba_std"].notna().any():
                axis.fill_between(line["progress"], line["ba_mean"] - line["ba_std"], line["ba_mean"] + line["ba_std"],
                                  alpha=0.12)
        axis.axhline(0.5, color="grey", linewidth=0.8, linestyle=":")
        axis.set_title(f"α = {alpha:g}", fontsize=10)
        axis.set_xlabel("progress (normalised time)")
        axis.set_ylim(*ba_limits(table))
    axes[0][0].set_ylabel("balanced accuracy")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    figure.suptitle(protocol, fontsize=11)
    figure.tight_layout()
    return save_figure(figure, path)


def ba_limits(curves: pd.DataFrame) -> tuple[float, float]:
    """The balanced-accuracy axis: from 0.3, or lower where a curve or its ±std band goes lower, to 1.02."""
    low = (curves["ba_mean"] - curves["ba_std"].fillna(0.0)).min()
    high = (curves["ba_mean"] + curves["ba_std"].fillna(0.0)).max()
    return (max(0.0, min(0.3, float(low) - 0.02)) if pd.notna(low) else 0.3,
            max(1.02, float(high) + 0.02) if pd.notna(high) else 1.02)


def plot_confusion(confusion: pd.DataFrame, detector: str, path: str | os.PathLike[str]) -> Path:
    """Injected mode (rows) against diagnosed mode (columns) for one detector, row-normalised."""
    plt = pyplot()
    table = confusion[confusion["detector"] == detector].pivot_table(
        index="failure_mode", columns="diagnosed_mode", values="count", aggfunc="sum", fill_value=0)
    shares = table.to_numpy() / np.maximum(table.to_numpy().sum(axis=1, keepdims=True), 1)
    figure, axis = plt.subplots(figsize=(1.6 + 1.0 * table.shape[1], 1.0 + 0.6 * table.shape[0]))
    axis.imshow(shares, vmin=0, vmax=1, cmap="Blues")
    axis.set_xticks(range(table.shape[1]), table.columns, rotation=30, ha="right")
    axis.set_yticks(range(table.shape[0]), table.index)
    for i in range(table.shape[0]):
        for j in range(table.shape[1]):
            axis.text(j, i, f"{int(table.iat[i, j])}", ha="center", va="center", fontsize=8,
                      color="white" if shares[i, j] > 0.6 else "black")
    axis.set_xlabel("diagnosed")
    axis.set_ylabel("injected")
    axis.set_title(detector, fontsize=10)
    figure.tight_layout()
    return save_figure(figure, path)
