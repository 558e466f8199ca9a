"""Noise on the expert's executed actions: what runs is perturbed, what is recorded is what the expert commanded."""

from __future__ import annotations

import gymnasium
import numpy as np
import pandas as pd
import pytest

from harness.collect import EpisodeSpec, run_episode
from harness.errors import ConfigurationError
from plugins.policies.checkpoints import CheckpointInfo
from plugins.policies.demo_noise import DemoNoise, NoisyExecution
from plugins.policies.training import train_policy
from tests.helpers import TINY_ACT

ENV = "pybullet:pick_cube"


class ExecutedActions(gymnasium.Wrapper):
    """Keeps every action the environment below it is stepped with."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.executed: list[np.ndarray] = []

    def step(self, action):
        self.executed.append(np.array(action, copy=True))
        return self.env.step(action)


def _noisy_episode(noise: DemoNoise, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The (recorded, executed) actions of one expert episode under ``noise``."""
    spec = EpisodeSpec(ENV, seed)
    spy = ExecutedActions(spec.make_env())
    try:
        result = run_episode(spec, env=NoisyExecution(spy, noise))
    finally:
        spy.close()
    assert not result.errored, result.error
    return result.actions, np.stack(spy.executed)


def test_noisy_execution_runs_correlated_noise_and_records_the_commanded_actions():
    recorded, executed = _noisy_episode(DemoNoise(std=0.05, correlation_steps=5))
    assert recorded.shape == executed.shape and len(recorded) > 20
    offset = executed - recorded
    inside = np.abs(executed) < 0.999  # the action space is [-1, 1]; clipped entries carry less than the noise
    assert 0.03 < offset[inside].std() < 0.07
    lag_one = np.corrcoef(offset[:-1].ravel(), offset[1:].ravel())[0, 1]
    assert 0.6 < lag_one < 0.95  # exp(-1/5) = 0.82 for an Ornstein-Uhlenbeck process of 5 steps
    again_recorded, again_executed = _noisy_episode(DemoNoise(std=0.05, correlation_steps=5))
    assert np.array_equal(again_executed, executed) and np.array_equal(again_recorded, recorded)  # seeded
    other_recorded, other_executed = _noisy_episode(DemoNoise(std=0.05, correlation_steps=5), seed=4)
    assert not np.allclose((other_executed - other_recorded)[:5], offset[:5])  # each episode its own stream


def test_independent_noise_has_no_memory_and_zero_noise_changes_nothing():
    recorded, executed = _noisy_episode(DemoNoise(std=0.05))
    offset = executed - recorded
    assert abs(np.corrcoef(offset[:-1].ravel(), offset[1:].ravel())[0, 1]) < 0.2
    clean_recorded, clean_executed = _noisy_episode(DemoNoise(std=0.0))
    assert np.array_equal(clean_recorded, clean_executed)
    baseline = run_episode(EpisodeSpec(ENV, 3))
    assert np.array_equal(baseline.actions, clean_recorded)


@pytest.mark.parametrize(("fields", "message"), [({"std": -0.1}, "std must be"),
                                                 ({"std": float("nan")}, "std must be"),
                                                 ({"std": 0.1, "correlation_steps": 0.5}, "correlation_steps")])
def test_demo_noise_refuses_bad_fields(fields, message):
    with pytest.raises(ValueError, match=message):
        DemoNoise(**fields)


def _demo_states(checkpoint) -> pd.Series:
    return pd.concat(pd.read_parquet(path) for path in sorted((checkpoint / "demos" / "data").rglob("*.parquet")))[
        "observation.state"].map(tuple)


def test_training_on_noisy_demos_records_the_noise_and_continues_only_with_the_same(tmp_path):
    noise = {"std": 0.05, "correlation_steps": 5.0}
    out = tmp_path / "noisy"
    info = train_policy("lerobot-act", ENV, out, demos=2, steps=1, batch_size=8, overrides=TINY_ACT, demo_noise=noise)
    assert CheckpointInfo.read(out).demo_noise == noise == info.demo_noise
    clean = train_policy("lerobot-act", ENV, tmp_path / "clean", demos=2, steps=1, batch_size=8, overrides=TINY_ACT)
    assert clean.demo_noise is None
    assert not _demo_states(out).equals(_demo_states(tmp_path / "clean"))  # the noise reached the recording
    with pytest.raises(ConfigurationError, match=r"demo_noise None \(asked \{'std': 0.05"):
        train_policy("lerobot-act", ENV, tmp_path / "x", demos=2, steps=1, batch_size=8, overrides=TINY_ACT,
                     continue_from=tmp_path / "clean", demo_noise=noise)
    continued = train_policy("lerobot-act", ENV, tmp_path / "more", demos=2, steps=1, batch_size=8,
                             overrides=TINY_ACT, continue_from=out, demo_noise=DemoNoise(**noise))
    assert continued.steps == 2 and continued.demo_noise == noise
    zero = train_policy("lerobot-act", ENV, tmp_path / "zero", demos=2, steps=1, batch_size=8, overrides=TINY_ACT,
                        demo_noise={"std": 0.0})
    assert zero.demo_noise is None and _demo_states(tmp_path / "zero").equals(_demo_states(tmp_path / "clean"))


def test_the_cli_passes_demo_noise_and_ema_decay_only_when_asked_and_refuses_a_negative_noise(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    import harness
    from harness.cli import app

    monkeypatch.setattr("harness.registry._default", None)
    calls = []

    def trainer(policy_id, env_id, out, **options):
        calls.append(options)
        return CheckpointInfo(policy_id, env_id, "state", 1, 10, 1, 32, 0, 0.5)

    harness.register("policies", "noisy-trainable", "plugins.policies.scripted:ScriptedPolicy", trainer=trainer)
    command = ["train-policy", "--policy", "noisy-trainable", "--env", ENV, "--out", str(tmp_path / "ckpt")]
    runner = CliRunner()
    assert runner.invoke(app, command, terminal_width=200).exit_code == 0
    assert runner.invoke(app, [*command, "--demo-noise", "0.02", "--demo-noise-steps", "8"]).exit_code == 0
    assert "demo_noise" not in calls[0] and calls[1]["demo_noise"] == {"std": 0.02, "correlation_steps": 8.0}
    refused = runner.invoke(app, [*command, "--demo-noise", "-0.1"], terminal_width=200)
    assert refused.exit_code == 2 and "--demo-noise must be >= 0" in refused.output and len(calls) == 2
    assert runner.invoke(app, [*command, "--ema-decay", "0.999"]).exit_code == 0
    assert "ema_decay" not in calls[0] and calls[2]["ema_decay"] == 0.999 and "demo_noise" not in calls[2]
