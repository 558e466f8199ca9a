"""Late mean fusion against one joint model, for tri-info and for its floor, in-domain, over split seeds.

    .venv/bin/python benchmarks/suites/fusion_study.py benchmarks/suites/v1.toml --seeds 0 1 2 \
        [--protocol "id: act ManiSkill"] [--out rows.csv]

``tri-info`` fits one GRU per signal and fuses them late (the mean of their probabilities, the paper's
§3.3); its floor ``tri-info-summary`` fits one logistic regression on the running summaries of all three
signals together. So "tri-info against its floor" compares a GRU with a running summary and, at the same
time, late fusion with joint fitting. This study separates the two on the same splits as
``floor_study.py``. Per protocol and seed it reports the test AUC (max-pooled) of:

* ``tri-info-summary``: the floor as registered (joint: 12 features, 4 per signal);
* ``floor, <signal> alone``: the same logistic regression on one signal's 4 features (tri-info's scaled signals,
  which are the floor's);
* ``late floor``: the mean of those three probabilities, the floor under tri-info's fusion;
* ``tri-info`` at its defaults and ``tri-info, <signal> alone`` (one of its GRUs);
* ``joint GRU`` and ``joint GRU fan-in``: one :class:`~harness.detect.gru.SignalGRU` with tri-info's
  hyperparameters reading the three scaled signals together (input dimension 3), with torch's and with
  fan-in input weights (``input_init``). Outside the paper, which trains one GRU per signal;
* ``late + joint GRU fan-in``: the mean of tri-info's three probabilities and the fan-in joint GRU's, late
  fusion with the joint GRU as a fourth member.

It prints the summary table of ``floor_study.py`` (each row's paired gap to the floor with its 95% interval);
``--out`` writes the per-seed rows as CSV.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import pandas as pd
from floor_study import FLOOR, fused, in_domain_splits, study_row, summarise

from harness import make_detector
from harness.detect.gru import SignalGRU
from plugins.detectors.logreg import running_summary
from plugins.detectors.step_logreg import fit_step_logreg, predict_steps


def summary_logreg(train: list[np.ndarray], labels: np.ndarray, test: list[np.ndarray]) -> list[np.ndarray]:
    """The floor's model on other columns: per-step P(failure) on ``test`` of a logistic regression fitted on the
    running summaries of ``train``'s (T, m) signals."""
    model = fit_step_logreg([running_summary(z) for z in train], labels)
    return [predict_steps(model, running_summary(z)) for z in test]


def joint_gru(detector: Any, train: list[np.ndarray], labels: np.ndarray, seed: int, **params: Any) -> SignalGRU:
    """One GRU with ``detector``'s GRU hyperparameters (``params`` overriding them) on all its signals at once."""
    return SignalGRU(**{**SignalGRU.like(detector).get_params(), **params}).fit(train, labels, seed=seed)


def study(matrix_path: str, seeds: list[int], names: list[str] | None = None) -> pd.DataFrame:
    """One row per split and model of the module docstring: its test AUC, max-pooled scores and labels."""
    rows = []
    for protocol, seed, train, test in in_domain_splits(matrix_path, seeds, names):
        labels, train_labels = test.labels(), train.labels()
        floor = make_detector(FLOOR).fit(train, seed=seed)
        rows.append(study_row(protocol, seed, FLOOR, floor.score(test), labels))
        detector = make_detector("tri-info").fit(train, seed=seed)
        z_train, z_test = detector.normalised_signals(train), detector.normalised_signals(test)
        alone = []
        for q, signal in enumerate(detector.signal_names):
            alone.append(summary_logreg([z[:, [q]] for z in z_train], train_labels, [z[:, [q]] for z in z_test]))
            rows.append(study_row(protocol, seed, f"floor, {signal} alone", alone[-1], labels))
        rows.append(study_row(protocol, seed, "late floor", [np.mean(np.stack(p, axis=1), axis=1)
                                                               for p in zip(*alone)], labels))
        probabilities = detector.probabilities(test)
        rows.append(study_row(protocol, seed, "tri-info", fused(detector, probabilities), labels))
        for signal in detector.signal_names:
            rows.append(study_row(protocol, seed, f"tri-info, {signal} alone",
                                  fused(detector, probabilities, [signal]), labels))
        joint = {label: joint_gru(detector, z_train, train_labels, seed, input_init=init).predict_proba(z_test)
                 for label, init in (("joint GRU", "torch"), ("joint GRU fan-in", "fan_in"))}
        rows.extend(study_row(protocol, seed, label, probabilities, labels) for label, probabilities in joint.items())
        members = [np.column_stack([p, j]) for p, j in zip(probabilities, joint["joint GRU fan-in"])]
        rows.append(study_row(protocol, seed, "late + joint GRU fan-in", [m.mean(axis=1) for m in members], labels))
        print(f"{protocol} seed {seed}: " + ", ".join(f"{r['detector']} {r['auc']:.3f}" for r in rows
                                                     if r["protocol"] == protocol and r["seed"] == seed), flush=True)
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("matrix")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--protocol", action="append", help="an in-domain protocol's name (default: all of them)")
    parser.add_argument("--out", help="CSV of the per-seed rows")
    args = parser.parse_args()
    rows = study(args.matrix, args.seeds, args.protocol)
    if args.out:
        rows.drop(columns=["scores", "labels"]).to_csv(args.out, index=False)
    print(summarise(rows).drop(columns=["train loss", "train auc", "fit s"]).round(3).to_markdown(index=False))


if __name__ == "__main__":
    main()
