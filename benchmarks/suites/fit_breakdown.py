"""Where a default tri-info fit spends its time: the VAE projection, the signals, and the GRUs.

    .venv/bin/python benchmarks/suites/fit_breakdown.py [--rollouts 300] [--steps 400] [--embedding 256]

On synthetic rollouts of the given size, times the projection's fit (both VAEs at their defaults), the
windowed metrics of every rollout (no cache), and one GRU epoch of one signal at the defaults, and prints
the estimate of a whole fit (GRUs x ``epochs``, in rounds of as many threads as torch may use, as
:func:`harness.detect.gru.fit_independent` runs them) for each fusion: ``late``, the paper's three GRUs, and
the default ``select``, which fits the four candidate members (three signal GRUs and the joint one) on the
training rollouts less the selection fraction, then refits the chosen fusion's (one, three or four) on all.
One GRU epoch stands for all of them: every epoch and member has the same shape of work (the joint GRU
reads three columns instead of one, next to nothing at hidden 256), and an epoch's time scales with the
rollouts it reads. ``benchmarks/test_detect_bench.py::tri-info-fit`` times the
whole fit in one go.
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.gru import SignalGRU
from harness.detect.signals import InfoSignals
from harness.info import MetricScaler, SignalCache
from plugins.detectors.info import TriInfoDetector


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=300)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--embedding", type=int, default=256)
    args = parser.parse_args()
    train = make_synthetic_rollouts(args.rollouts, seed=0, length=(args.steps, args.steps),
                                    state_emb_dim=args.embedding, action_emb_dim=args.embedding)
    detector = TriInfoDetector()
    started = time.perf_counter()
    signals = InfoSignals.of(detector)
    signals.cache = SignalCache(None)
    signals.fit(train, seed=0)
    projection_s = time.perf_counter() - started
    started = time.perf_counter()
    values = signals.compute(train)
    signals_s = time.perf_counter() - started
    scaler = MetricScaler(detector.scaling, detector.clip).fit(values)
    first_signal = [scaler.transform(v)[:, 0] for v in values]
    threads = torch.get_num_threads()
    signals_n = len(detector.signal_names)
    torch.set_num_threads(1 if signals_n > 1 else threads)  # fit_independent's threads, each fit single-threaded
    started = time.perf_counter()
    SignalGRU(**{**SignalGRU.like(detector).get_params(), "epochs": 1}).fit(first_signal, train.labels())
    epoch_s = time.perf_counter() - started
    torch.set_num_threads(threads)

    def members_s(members: int, share: float = 1.0) -> float:
        """``members`` GRUs' epochs on ``share`` of the rollouts, in rounds of ``threads``."""
        return math.ceil(members / threads) * detector.epochs * epoch_s * share

    fixed_s = projection_s + signals_s
    late_s = members_s(signals_n)
    candidates_s = members_s(signals_n + 1, 1 - detector.selection_fraction)
    refits = {"joint": members_s(1), "late": late_s, "late+joint": members_s(signals_n + 1)}
    print(f"{args.rollouts} rollouts x {args.steps} steps, {args.embedding}-d embeddings: projection fit "
          f"{projection_s:.1f} s; signals {signals_s:.1f} s; one GRU epoch {epoch_s:.1f} s, in rounds of "
          f"{threads} thread(s) (more where the threads share memory bandwidth):")
    print(f"  late: {signals_n} GRUs x {detector.epochs} epochs ~ {late_s:.0f} s; a whole fit ~ "
          f"{fixed_s + late_s:.0f} s")
    print(f"  select: {signals_n + 1} candidates on {1 - detector.selection_fraction:.0%} of the rollouts ~ "
          f"{candidates_s:.0f} s, then the chosen fusion's refit: " + ", ".join(
              f"{name} {seconds:.0f} s" for name, seconds in refits.items()) + "; a whole fit ~ "
          f"{fixed_s + candidates_s + min(refits.values()):.0f}-{fixed_s + candidates_s + max(refits.values()):.0f} s")


if __name__ == "__main__":
    main()
