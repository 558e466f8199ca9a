"""Tri-Info against its summary floor, in-domain, under several GRU training options, over split seeds.

    .venv/bin/python benchmarks/suites/floor_study.py benchmarks/suites/v1.toml --seeds 0 1 2 3 \
        --variant "lr 1e-2: learning_rate=0.01" --variant "2000 updates: min_updates=2000" \
        [--protocol "id: act PyBullet"] [--out rows.csv]

For every in-domain protocol of the matrix and every seed it makes the cell's split (with the same top-up of
calibration successes as the runner), fits ``tri-info-summary`` and ``tri-info`` at their defaults, then refits
only tri-info's GRUs under each ``--variant`` (``label: key=value,key=value``, tri-info parameters) on the same
normalised signals, so that a variant differs from the default in its GRU training and nothing else, and scores
each row's GRUs one signal at a time (``<label>, <signal> alone``: the fusion of that GRU only). It prints,
per protocol and detector, the test AUC (max-pooled) per seed, its mean, the paired gap to the floor with its
95% interval (harness.eval.paired_auc_gap, the report's own), and the GRUs' mean final training loss and
training AUC (an underfitted GRU ends at the base-rate loss with a training AUC near 0.5). ``--out`` also
writes the rows as CSV.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

from harness import make_detector
from harness.data import RolloutSet, RolloutStore
from harness.detect.conformal import minimum_size
from harness.eval import auc_max_pooled
from harness.eval.metrics import max_pooled, paired_auc_gap
from harness.protocols.cells import HEADLINE_METHOD
from harness.protocols.matrix import load_matrix

FLOOR, DETECTOR, DEFAULT = "tri-info-summary", "tri-info", "default"


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``"label: key=value,key=value"`` → (label, params); values are read as None, int, float or kept as text."""
    label, _, assignments = text.partition(":")
    params: dict[str, Any] = {}
    for assignment in filter(None, (part.strip() for part in assignments.split(","))):
        key, _, value = assignment.partition("=")
        if value.strip() == "None":
            params[key.strip()] = None
            continue
        for kind in (int, float):
            try:
                params[key.strip()] = kind(value)
                break
            except ValueError:
                continue
        else:
            params[key.strip()] = value.strip()
    return label.strip(), params


def with_grus_refit(fitted: Any, params: dict[str, Any], train: Any, seed: int) -> Any:
    """A copy of fitted ``tri-info`` whose GRUs are retrained with ``params``; signals and scaler are shared."""
    unknown = set(params) - set(fitted.get_params())
    if unknown:
        raise SystemExit(f"unknown {DETECTOR} parameters {sorted(unknown)}")
    variant = copy.copy(fitted)
    for key, value in params.items():
        setattr(variant, key, value)
    return variant.fit_grus(fitted.normalised_signals(train), train.labels(), seed=seed)


def training_fit(detector: Any, train: Any) -> tuple[float, float]:
    """The GRUs' mean final training loss and the fused score's training AUC."""
    losses = [gru.history_["loss"][-1] for gru in detector.grus_.values()]
    return float(np.mean(losses)), auc_max_pooled(detector.score(train), train.labels())


def in_domain_splits(matrix_path: str, seeds: list[int],
                     names: list[str] | None = None) -> Iterator[tuple[str, int, RolloutSet, RolloutSet]]:
    """``(protocol name, seed, train, test)`` for every in-domain protocol of the matrix (or those ``names``)
    and seed: the cell's own split, with the runner's top-up of calibration successes, loaded."""
    matrix = load_matrix(matrix_path)
    chosen = [p for p in matrix.protocols if p.kind == "in-domain" and (not names or p.name in names)]
    if names and len(chosen) < len(names):
        missing = sorted(set(names) - {p.name for p in chosen})
        raise SystemExit(f"no in-domain protocol named {missing} in {matrix_path}")
    for config in chosen:
        rollouts = RolloutStore(matrix.store_path(config.store)).read()
        protocol = config.protocol()
        for seed in seeds:
            split = protocol.split(rollouts, seed, min_calibration_successes=minimum_size(min(matrix.alphas),
                                                                                         HEADLINE_METHOD))
            yield config.name, seed, split.train.load(), split.test.load()


def study(matrix_path: str, seeds: list[int], variants: list[tuple[str, dict[str, Any]]],
          names: list[str] | None = None) -> pd.DataFrame:
    rows = []
    for protocol, seed, train, test in in_domain_splits(matrix_path, seeds, names):
        labels = test.labels()
        started = time.perf_counter()
        floor = make_detector(FLOOR).fit(train, seed=seed)
        rows.append(study_row(protocol, seed, FLOOR, floor.score(test), labels,
                              fit_s=time.perf_counter() - started))
        print(f"{protocol} seed {seed} {FLOOR}: AUC {rows[-1]['auc']:.3f}", flush=True)
        default: Any = None
        for label, params in [(DEFAULT, {})] + variants:
            started = time.perf_counter()
            if default is None:
                model = default = make_detector(DETECTOR).fit(train, seed=seed)
            else:
                model = with_grus_refit(default, params, train, seed)
            fit_s = time.perf_counter() - started
            loss, train_auc = training_fit(model, train)
            probabilities = model.probabilities(test)
            rows.append(study_row(protocol, seed, label, fused(model, probabilities), labels, train_loss=loss,
                                  train_auc=train_auc, fit_s=fit_s))
            print(f"{protocol} seed {seed} {label}: AUC {rows[-1]['auc']:.3f}, fit {fit_s:.0f} s", flush=True)
            for signal in model.signal_names:  # one GRU alone: is the fusion losing a signal?
                rows.append(study_row(protocol, seed, f"{label}, {signal} alone",
                                      fused(model, probabilities, [signal]), labels))
    return pd.DataFrame(rows)


def fused(detector: Any, probabilities: list[np.ndarray], signals: list[str] | None = None) -> list[np.ndarray]:
    """The fitted ``detector``'s scores from its per-signal ``probabilities`` (:meth:`probabilities`), fusing
    ``signals`` (default: its own ``fuse``), as ``detector.with_fusion(signals).score`` gives them, without
    recomputing the signals and GRUs for every subset."""
    return [detector.fusion_.fuse(p, signals or detector.fuse)[1] for p in probabilities]


def study_row(protocol: str, seed: int, detector: str, scores: list[np.ndarray], labels: np.ndarray,
              **extra: float) -> dict[str, Any]:
    """One study row: the test AUC, the max-pooled scores and labels (for the paired gap) and ``extra``."""
    return {"protocol": protocol, "seed": seed, "detector": detector, "auc": auc_max_pooled(scores, labels),
            "scores": max_pooled(scores), "labels": labels, **extra}


def summarise(rows: pd.DataFrame) -> pd.DataFrame:
    """Per protocol and detector: AUC per seed and mean, the paired gap to the floor, the GRUs' training fit."""
    out = []
    for (protocol, detector), group in rows.groupby(["protocol", "detector"], sort=False):
        floor = rows[(rows.protocol == protocol) & (rows.detector == FLOOR)].set_index("seed")
        gap = paired_auc_gap([(r.scores, floor.loc[r.seed, "scores"], r.labels) for r in group.itertuples()])
        out.append({"protocol": protocol, "detector": detector,
                    "auc per seed": " ".join(f"{v:.3f}" for v in group.auc), "auc mean": group.auc.mean(),
                    "gap to floor": gap.gap, "gap 95%": f"[{gap.low:+.3f}, {gap.high:+.3f}]",
                    "train loss": group.get("train_loss", pd.Series(dtype=float)).mean(),
                    "train auc": group.get("train_auc", pd.Series(dtype=float)).mean(),
                    "fit s": group.get("fit_s", pd.Series(dtype=float)).mean()})
    return pd.DataFrame(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("matrix")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--variant", action="append", default=[], help='"label: key=value,key=value"')
    parser.add_argument("--protocol", action="append", help="an in-domain protocol's name (default: all of them)")
    parser.add_argument("--out", help="CSV of the per-seed rows")
    args = parser.parse_args()
    rows = study(args.matrix, args.seeds, [parse_variant(v) for v in args.variant], args.protocol)
    if args.out:
        rows.drop(columns=["scores", "labels"]).to_csv(args.out, index=False)
    print(summarise(rows).round(3).to_markdown(index=False))


if __name__ == "__main__":
    main()
