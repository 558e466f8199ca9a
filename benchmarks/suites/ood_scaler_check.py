"""Does tri-info go constant out of distribution because its metric scaler is the source's? One OOD cell.

    .venv/bin/python benchmarks/suites/ood_scaler_check.py benchmarks/suites/v2-panda.toml \
        "cross-model: scripted-noisy -> act pull" [--seed 2]

Fits tri-info as the protocol's cell does (the plugin's out-of-distribution parameters: hidden 32, projections
refitted on the target's rollouts) and prints, per signal, the share of scored steps whose scaled value lies
beyond the clip: on the source's training rollouts, and on the target's test rollouts under the source's
scaler. Then it refits the scaler on the target's test rollouts, label-free (as the projection is refitted),
and prints the max-pooled AUC and the number of distinct pooled scores under each scaler. A target whose steps
all clip feeds the GRUs one constant input, and so gets (nearly) one score.
"""

from __future__ import annotations

import argparse

import numpy as np

from harness import make_detector
from harness.data import RolloutStore
from harness.detect.conformal import minimum_size
from harness.eval import binary_auc, max_pooled
from harness.info.normalize import MetricScaler
from harness.protocols.cells import HEADLINE_METHOD, detector_params
from harness.protocols.matrix import expand, load_matrix


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("matrix")
    parser.add_argument("protocol")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    matrix = load_matrix(args.matrix)
    cell = next((c for c in expand(matrix) if c.protocol.name == args.protocol and c.detector_label == "tri-info"
                 and c.seed == args.seed), None)
    if cell is None:
        raise SystemExit(f"no tri-info cell of protocol {args.protocol!r} at seed {args.seed} in {args.matrix}")
    rollouts = RolloutStore(matrix.store_path(cell.protocol.store)).read()
    split = cell.protocol.protocol().split(rollouts, args.seed, min_calibration_successes=minimum_size(
        min(matrix.alphas), HEADLINE_METHOD))
    detector = make_detector("tri-info", **detector_params(cell)).fit(split.train, seed=args.seed)
    test = split.test.load()
    source = detector.scaler_
    print(f"signals {detector.signal_names}, clip {source.clip}")
    print("source training steps beyond the clip:", _clipped_share(detector.normalised_signals(split.train.load(),
                                                                                             clipped=False), source))
    scaled = detector.normalised_signals(test, clipped=False)
    print("target test steps beyond the clip, source scaler:", _clipped_share(scaled, source))
    raw = [z * source.scale_ + source.center_ for z in scaled]
    for name, scaler in (("source scaler", source), ("target scaler", MetricScaler(source.scaling, source.clip).fit(raw))):
        detector.scaler_ = scaler
        pooled = max_pooled(detector.score(test))
        print(f"{name}: AUC {binary_auc(test.labels(), pooled):.3f}, "
              f"{len(np.unique(pooled))} distinct pooled scores over {len(test)} test rollouts")


def _clipped_share(scaled: list[np.ndarray], scaler: MetricScaler) -> list[float]:
    """Per signal, the share of scored steps with |z| at or beyond the scaler's clip."""
    steps = np.vstack(scaled)
    steps = steps[np.isfinite(steps).all(axis=1)]
    return [round(float(share), 3) for share in (np.abs(steps) >= scaler.clip).mean(axis=0)]


if __name__ == "__main__":
    main()
