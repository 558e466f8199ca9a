"""Can tri-info's GRUs fit their own training set? A check of capacity against signal, on one in-domain split.

    .venv/bin/python benchmarks/suites/gru_fit_check.py benchmarks/suites/v1.toml "id: act ManiSkill" [--seed 0]

Fits tri-info's projection and scaler on the protocol's training split, then, per signal, a SignalGRU at the
defaults and an unregularised one (hidden 32, learning rate 1e-2, no weight decay or dropout, 150 epochs), and
prints the range of the scaled signal, each GRU's first and last training loss and its max-pooled training
AUC beside the base-rate entropy. A GRU that cannot lower its loss below the base rate even unregularised is
limited by its signal, not by its optimisation.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from harness import make_detector
from harness.data import RolloutStore
from harness.detect.conformal import minimum_size
from harness.detect.gru import SignalGRU
from harness.eval import auc_max_pooled
from harness.protocols.cells import HEADLINE_METHOD
from harness.protocols.matrix import load_matrix

UNREGULARISED = {"hidden_size": 32, "learning_rate": 1e-2, "weight_decay": 0.0, "dropout": 0.0, "epochs": 150}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("matrix")
    parser.add_argument("protocol")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    matrix = load_matrix(args.matrix)
    config = next((p for p in matrix.protocols if p.name == args.protocol), None)
    if config is None:
        raise SystemExit(f"no protocol named {args.protocol!r} in {args.matrix}")
    rollouts = RolloutStore(matrix.store_path(config.store)).read()
    split = config.protocol().split(rollouts, args.seed, min_calibration_successes=minimum_size(
        min(matrix.alphas), HEADLINE_METHOD))
    train = split.train.load()
    labels = train.labels()
    detector = make_detector("tri-info", epochs=1).fit(train, seed=args.seed)  # projection and scaler only
    normalised = detector.normalised_signals(train)
    rate = labels.mean()
    print(f"{len(train)} training rollouts, failure rate {rate:.3f}, base-rate entropy "
          f"{-(rate * np.log(rate) + (1 - rate) * np.log(1 - rate)):.3f}")
    for column, name in enumerate(detector.signal_names):
        signal = [z[:, column] for z in normalised]
        scored = np.concatenate([s[np.isfinite(s)] for s in signal])
        print(f"{name}: scaled values mean {scored.mean():.2f}, std {scored.std():.2f}, "
              f"range [{scored.min():.2f}, {scored.max():.2f}]")
        for label, params in (("defaults", {}), ("unregularised", UNREGULARISED)):
            started = time.perf_counter()
            gru = SignalGRU(**params).fit(signal, labels, seed=args.seed + column)
            print(f"  {label}: training loss {gru.history_['loss'][0]:.3f} -> {gru.history_['loss'][-1]:.3f}, "
                  f"training AUC {auc_max_pooled(gru.predict_proba(signal), labels):.3f}, "
                  f"{time.perf_counter() - started:.0f} s", flush=True)


if __name__ == "__main__":
    main()
