"""The online monitor in a robot's control loop: a trained ACT acts, Tri-Info watches every step.

    .venv/bin/python scripts/control_loop.py [STORE] [CHECKPOINT] [ENV] [POLICY-NAME]

Defaults are the v1 benchmark's PyBullet pull ACT (``bash benchmarks/suites/v1.sh train``). The detector is
fitted and calibrated on that policy's stored rollouts; then five fresh episodes, as long as the longest
stored one (the horizon the monitor's threshold was calibrated over), run with the monitor in the loop,
printing the first alarm, its diagnosed mode and the cost of the monitor against the policy call.
"""

from __future__ import annotations

import sys
import time

import numpy as np

import harness
from harness.data import RolloutStore


def main(store: str = "runs/v1/store", checkpoint: str = "runs/v1/ckpt/act-pb-pull",
         env_id: str = "pybullet:pull_cube", policy_name: str = "act") -> None:
    rollouts = RolloutStore(store).read(policy=policy_name, env=env_id)
    train, calibration, _ = rollouts.split((0.6, 0.2, 0.2), seed=0)
    detector = harness.make_detector("tri-info").fit(train, seed=0).calibrate(calibration, alpha=0.1)
    horizon = int(rollouts.lengths().max())
    env = harness.make_env(env_id, seed=0, terminate_on_success=False, max_steps=horizon)
    policy = harness.make_policy("lerobot-act", checkpoint=checkpoint)
    monitor = detector.monitor(horizon=horizon)
    policy_s, monitor_s = [], []
    for seed in range(1000, 1005):
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        monitor.reset()
        first_alarm, succeeded = None, False
        for t in range(horizon):
            started = time.perf_counter()
            action = policy.act(obs)
            record = policy.last_record()
            acted = time.perf_counter()
            result = monitor.step(record.state_emb, record.action_emb)
            monitor_s.append(time.perf_counter() - acted)
            policy_s.append(acted - started)
            if result.alarm and first_alarm is None:
                first_alarm = (t, result.mode, result.drivers)  # a real robot would stop or hand over here
            obs, _, terminated, truncated, info = env.step(action)
            succeeded |= info["success"]
            if terminated or truncated:
                break
        print(f"seed {seed}: success={succeeded}, first alarm (step, mode, drivers)={first_alarm}")
    calls = "a call every step, temporally ensembled" if policy.ensembling else \
        f"a call every {policy.exec_horizon} steps"
    print(f"per step ({len(policy_s)} steps): policy median {np.median(policy_s) * 1e3:.2f} ms, mean "
          f"{np.mean(policy_s) * 1e3:.2f} ms ({calls}); monitor median {np.median(monitor_s) * 1e6:.0f} µs, mean "
          f"{np.mean(monitor_s) * 1e6:.0f} µs: {np.median(monitor_s) / np.median(policy_s):.1%} of the policy's median")


if __name__ == "__main__":
    main(*sys.argv[1:])
