"""Where a default tri-info fit spends its time: the VAE projection, the signals, and the GRUs.

    .venv/bin/python benchmarks/suites/fit_breakdown.py [--rollouts 300] [--steps 400] [--embedding 256]

On synthetic rollouts of the given size, times the projection's fit (both VAEs at their defaults), the
windowed metrics of every rollout (no cache), and one GRU epoch of one signal at the defaults, and prints
the estimate of a whole default fit (three GRUs x ``epochs``, in rounds of as many threads as torch may use,
as :func:`harness.detect.gru.fit_independent` runs them). One GRU epoch stands for all of them: every epoch
and signal has the same shape of work. ``benchmarks/test_detect_bench.py::tri-info-fit`` times the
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
    rounds = math.ceil(signals_n / threads)  # fit_independent's threads, each fit single-threaded
    torch.set_num_threads(1 if signals_n > 1 else threads)
    started = time.perf_counter()
    SignalGRU(**{**SignalGRU.like(detector).get_params(), "epochs": 1}).fit(first_signal, train.labels())
    epoch_s = time.perf_counter() - started
    torch.set_num_threads(threads)
    grus_s = rounds * detector.epochs * epoch_s
    print(f"{args.rollouts} rollouts x {args.steps} steps, {args.embedding}-d embeddings: projection fit "
          f"{projection_s:.1f} s; signals {signals_s:.1f} s; one GRU epoch {epoch_s:.1f} s, so "
          f"{signals_n} GRUs x {detector.epochs} epochs in {rounds} round(s) of {threads} "
          f"thread(s) ~ {grus_s:.0f} s (more where the threads share memory bandwidth); "
          f"a whole fit ~ {projection_s + signals_s + grus_s:.0f} s")


if __name__ == "__main__":
    main()
