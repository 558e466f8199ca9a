"""Choosing tri-info's fusion on a validation split of the training rollouts, in-domain, over split seeds.

    .venv/bin/python benchmarks/suites/selection_study.py benchmarks/suites/v1.toml --seeds 0 1 2 \
        [--protocol "id: act ManiSkill"] [--validation 0.25] [--out rows.csv] [--pickle rows.pkl]

``fusion_study.py`` found that which fusion of tri-info's GRUs beats its floor depends on the source: late
fusion (the paper's mean of one GRU per signal) on the synthetic planted failures and the Panda scripted-noisy
sources, a joint GRU (one GRU reading the three signals, fan-in input weights) on v1's learned-policy sources.
This study asks whether a held-out part of the training rollouts can tell which, per split, as tri-info's
``fusion="select"`` does. For every in-domain protocol and seed it fits tri-info with ``fusion="late+joint"``
(every member, on all training rollouts), refits its GRUs without a stratified ``--validation`` fraction of
the training rollouts (:func:`~harness.detect.gru.stratified_split`, ``fusion="select"``'s split), and scores
the three candidate fusions (``late``, ``late+joint``: the mean of the four probabilities, ``joint``) on the
held-out rollouts by max-pooled AUC (``fusion="select"``'s rule) and by per-step log loss
(:func:`~harness.eval.per_step_log_loss`). Rows (test AUC, max-pooled):

* ``tri-info-summary`` (the floor), and each candidate fitted on all training rollouts (``<candidate>``; ``late``
  is the paper's fusion, tri-info's default before ``"select"``);
* ``<candidate>, subset``: the candidate fitted without the held-out rollouts;
* ``selected by auc`` (what ``fusion="select"``, tri-info's default, fits) and ``selected by loss``: the
  candidate the held-out rollouts prefer (ties: the order above), refitted on all training rollouts;
  ``..., subset``: the same choice without the refit.

With ``--folds K`` (K ≥ 2) the choice is also made on out-of-fold scores: the training rollouts in K
stratified folds, each fold scored by the members fitted on the other K − 1, so every training rollout is
held out once and the choice reads all of them instead of a quarter (``selected by K-fold auc``, refitted
on all training rollouts like the others). Its members' fitting is K folds on (K − 1) / K of the rollouts,
4 (K − 1) / 3 times the held-out quarter's (four members on three quarters). Each row carries the held-out
AUC and loss of its candidate (``--pickle`` keeps the held-out max-pooled scores too) and, for the selected
rows, which it chose. ``synthetic`` in place of a matrix runs the planted failures of
``tests/test_tri_info.py`` (seed 0 is that test's set).
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd
from floor_study import DETECTOR, FLOOR, in_domain_splits, study_row, summarise

from harness import make_detector
from harness.detect.gru import stratified_split
from harness.eval import auc_max_pooled, per_step_log_loss
from harness.eval.metrics import max_pooled

CANDIDATES = ("late", "late+joint", "joint")  # harness.detect.pipeline.FUSIONS, in its order


def stratified_folds(labels: np.ndarray, folds: int, seed: int) -> list[np.ndarray]:
    """``folds`` disjoint sets of rollout rows covering every rollout, each class dealt out evenly, drawn with
    ``seed``."""
    rng = np.random.default_rng(seed)
    dealt: list[list[int]] = [[] for _ in range(folds)]
    for value in np.unique(labels):
        for index, row in enumerate(rng.permutation(np.flatnonzero(labels == value))):
            dealt[index % folds].append(int(row))
    return [np.sort(np.array(rows, dtype=int)) for rows in dealt]


def cross_fitted_aucs(full: Any, z_train: list[np.ndarray], labels: np.ndarray, folds: int,
                      seed: int) -> dict[str, float]:
    """Each candidate's max-pooled AUC on out-of-fold scores: every fold scored by the members fitted on the
    other folds (the same GRU seed as the held-out quarter's members)."""
    out_of_fold: list[Any] = [None] * len(labels)
    for held in stratified_folds(labels, folds, seed):
        kept = np.setdiff1d(np.arange(len(labels)), held)
        model = copy.copy(full).fit_grus([z_train[i] for i in kept], labels[kept], seed=seed)
        for row, probabilities in zip(held, model._probabilities([z_train[i] for i in held])):
            out_of_fold[row] = probabilities
    return {name: auc_max_pooled(full._mean_of(out_of_fold, full.members_of(name)), labels) for name in CANDIDATES}


def split_rows(protocol: str, seed: int, train: Any, test: Any, fraction: float, folds: int = 0,
               **params: Any) -> list[dict[str, Any]]:
    """The module docstring's rows for one split; ``params`` are tri-info parameters besides its defaults."""
    rows = []
    labels, train_labels = test.labels(), train.labels()
    rows.append(study_row(protocol, seed, FLOOR, make_detector(FLOOR, **params).fit(train, seed=seed).score(test),
                          labels))
    full = make_detector(DETECTOR, fusion="late+joint", **params).fit(train, seed=seed)  # every member, all rollouts
    z_train = full.normalised_signals(train)
    kept, held = stratified_split(train_labels, fraction, seed)
    subset = copy.copy(full).fit_grus([z_train[i] for i in kept], train_labels[kept], seed=seed)
    on_held = subset._probabilities([z_train[i] for i in held])
    validation = {}
    for name in CANDIDATES:
        members = full.members_of(name)
        held_p = subset._mean_of(on_held, members)
        validation[name] = (auc_max_pooled(held_p, train_labels[held]),
                            per_step_log_loss(held_p, train_labels[held]))
        for label, model in ((name, full), (f"{name}, subset", subset)):
            rows.append(study_row(protocol, seed, label, model._mean_of(model.probabilities(test), members), labels,
                                  val_auc=validation[name][0], val_loss=validation[name][1],
                                  val_scores=max_pooled(held_p), val_labels=train_labels[held]))
    by_label = {row["detector"]: row for row in rows}
    for rule, best in (("auc", max(CANDIDATES, key=lambda c: validation[c][0])),
                       ("loss", min(CANDIDATES, key=lambda c: validation[c][1]))):
        for label, source in ((f"selected by {rule}", best), (f"selected by {rule}, subset", f"{best}, subset")):
            rows.append({**by_label[source], "detector": label, "chose": best})
    if folds >= 2:
        crossed = cross_fitted_aucs(full, z_train, train_labels, folds, seed)
        best = max(CANDIDATES, key=lambda c: crossed[c])
        rows.append({**by_label[best], "detector": f"selected by {folds}-fold auc", "chose": best,
                     "val_auc": crossed[best], "val_loss": np.nan})
        print(f"{protocol} seed {seed}: {folds}-fold " + ", ".join(f"{c} {a:.3f}" for c, a in crossed.items())
              + f" -> {best} {by_label[best]['auc']:.3f}", flush=True)
    print(f"{protocol} seed {seed}: " + ", ".join(f"{r['detector']} {r['auc']:.3f}" for r in rows)
          + " | validation " + ", ".join(f"{c} {a:.3f}/{l:.3f}" for c, (a, l) in validation.items()), flush=True)
    return rows


def synthetic_splits(seeds: list[int]) -> Iterator[tuple[str, int, Any, Any]]:
    """``tests/test_tri_info.py``'s planted failures: 200 training and 90 test rollouts per seed."""
    from harness.data.synthetic import make_synthetic_rollouts

    planted = dict(length=(60, 90), failure_rate=0.5, state_emb_dim=64, action_emb_dim=32)
    for seed in seeds:
        yield ("synthetic planted failures", seed, make_synthetic_rollouts(200, seed=3 * seed, id_prefix="train",
                                                                           **planted),
               make_synthetic_rollouts(90, seed=3 * seed + 2, id_prefix="test", **planted))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("matrix", help='a matrix TOML, or "synthetic" for the planted failures')
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--protocol", action="append", help="an in-domain protocol's name (default: all of them)")
    parser.add_argument("--validation", type=float, default=0.25, help="held-out fraction of the training rollouts")
    parser.add_argument("--folds", type=int, default=0, help="also choose on out-of-fold scores over K folds")
    parser.add_argument("--out", help="CSV of the per-seed rows")
    parser.add_argument("--pickle", help="the rows with their max-pooled scores and labels, for other rules")
    args = parser.parse_args()
    if args.matrix == "synthetic":
        splits, params = synthetic_splits(args.seeds), {"projection": "pca"}
    else:
        splits, params = in_domain_splits(args.matrix, args.seeds, args.protocol), {}
    rows = pd.DataFrame([row for split in splits for row in split_rows(*split, args.validation, args.folds, **params)])
    if args.out:
        rows.drop(columns=["scores", "labels", "val_scores", "val_labels"]).to_csv(args.out, index=False)
    if args.pickle:
        rows.to_pickle(args.pickle)
    print(summarise(rows).drop(columns=["train loss", "train auc", "fit s"]).round(3).to_markdown(index=False))
    chosen = rows.dropna(subset=["chose"]) if "chose" in rows else rows.iloc[:0]
    print(chosen.groupby(["detector", "protocol"])["chose"].agg(" ".join).to_markdown())


if __name__ == "__main__":
    main()
