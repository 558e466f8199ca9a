"""Replay a stored rollout through a calibrated monitor, step by step: what a control loop would have seen.

    .venv/bin/python scripts/replay_monitor.py [--store runs/demo/store] [--detector var]
                                               [--policy 'scripted(noise=1.0)']
                                               [--alpha 0.2] [--param KEY=VALUE ...]

Defaults are the quickstart's store (``make demo``) and its noise-1.0 expert rollouts (its ACT's have almost
no successes to calibrate on). The detector (any registered id, third-party plugins included) is fitted on
60% of the policy's rollouts, calibrated by ``harness.monitor`` on the next 20% at level α, and the first
failed rollout of the last 20% is streamed through the monitor one step at a time. Each line shows the step's
``score``, the calibrated ``threshold`` it is held to, ``alarm`` (score above threshold now) and ``alarmed``
(any alarm so far); the script ends by checking that the streamed scores equal the detector's offline
``score`` of the whole rollout.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import harness
from harness.contracts import step_records
from harness.data import RolloutSet, RolloutStore


def parse_param(text: str) -> tuple[str, object]:
    key, separator, value = text.partition("=")
    if not separator:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", default="runs/demo/store")
    parser.add_argument("--detector", default="var")
    parser.add_argument("--policy", default="scripted(noise=1.0)")
    parser.add_argument("--alpha", type=float, default=0.2)
    parser.add_argument("--param", type=parse_param, action="append", default=[], help="detector KEY=VALUE")
    args = parser.parse_args()

    rollouts = RolloutStore(args.store).read(policy=args.policy)
    if len(rollouts) == 0:
        raise SystemExit(f"{args.store}: no rollouts of policy {args.policy!r}")
    train, calibration, test = rollouts.split((0.6, 0.2, 0.2), seed=0)
    detector = harness.make_detector(args.detector, **dict(args.param)).fit(train, seed=0)
    failed = test.failures()
    rollout = (failed if len(failed) else test).load()[0]
    monitor = harness.monitor(detector, calibration, args.alpha, horizon=rollout.length)
    print(f"{rollout.episode_id} ({'failure' if not rollout.success else 'success'}, {rollout.length} steps), "
          f"{args.detector} at α = {args.alpha}, {'streaming' if monitor.streaming else 'batch rescoring'}")
    print(f"{'t':>4} {'score':>9} {'threshold':>9}  alarm  alarmed")
    streamed, first = [], None
    for t, record in enumerate(step_records(rollout)):
        step = monitor.update(record)
        streamed.append(step.score)
        first = t if first is None and step.alarm else first
        print(f"{t:>4} {step.score:>9.3f} {step.threshold:>9.3f}  {str(step.alarm):<5}  {step.alarmed}")
    offline = detector.score(RolloutSet([rollout]))[0]
    agree = np.allclose(streamed, offline, rtol=1e-6, atol=1e-9, equal_nan=True)
    print(f"first alarm: {'none' if first is None else f'step {first}'}; streamed scores "
          f"{'equal' if agree else 'DIFFER FROM'} the offline scores")
    if not agree:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
