"""How SAFE's results depend on its epoch count: test AUC and fit time per epoch setting (3 seeds).

Run: .venv/bin/python scripts/safe_epochs.py [safe-mlp|safe-lstm]  (about 15 minutes on two idle cores)
Data: synthetic rollouts (harness.data.synthetic, 160 train / 160 test, 60-90 steps, 28-d latent).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from harness import make_detector
from harness.data.synthetic import make_synthetic_rollouts
from harness.eval.metrics import auc_max_pooled

GRID = {"safe-mlp": (10, 25, 50, 100, 200, 400), "safe-lstm": (5, 15, 50)}


def main() -> None:
    train = make_synthetic_rollouts(160, seed=0, length=(60, 90), id_prefix="train")
    test = make_synthetic_rollouts(160, seed=1, length=(60, 90), id_prefix="test")
    print("| detector | epochs | test AUC (mean ± std, 3 seeds) | fit time (s) |\n|---|---|---|---|")
    for name, grid in GRID.items():
        if len(sys.argv) > 1 and name not in sys.argv[1:]:
            continue
        for epochs in grid:
            aucs, times = [], []
            for seed in range(3):
                start = time.perf_counter()
                detector = make_detector(name, epochs=epochs).fit(train, seed=seed)
                times.append(time.perf_counter() - start)
                aucs.append(auc_max_pooled(detector.score(test), test.labels()))
            print(f"| {name} | {epochs} | {np.mean(aucs):.3f} ± {np.std(aucs):.3f} | {np.median(times):.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
