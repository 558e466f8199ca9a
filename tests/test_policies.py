"""Policy plugins: tiny ACT and Diffusion trained offline on a few demos, their embeddings and chunks; scripted."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

import harness
from harness.collect import EpisodeSpec, run_episode
from harness.collect.episode import expert_policy
from harness.collect.collector import PolicyRef, plan, to_rollout
from harness.collect.fingerprint import checkpoint_sha256
from harness.data import RolloutStore
from harness.data.summary import embedding_rate
from harness.errors import ConfigurationError
from plugins.policies.checkpoints import CheckpointInfo
from plugins.policies.training import train_policy
from tests.helpers import TINY_ACT, TINY_DIFFUSION, suite_script

ENV = "pybullet:pick_cube"


@pytest.fixture(scope="module")
def act_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("policies") / "act"
    train_policy("lerobot-act", ENV, out, demos=2, steps=3, batch_size=8, overrides=TINY_ACT)
    return out


@pytest.fixture(scope="module")
def diffusion_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("policies") / "diffusion"
    train_policy("lerobot-diffusion", ENV, out, demos=2, steps=3, batch_size=8, overrides=TINY_DIFFUSION)
    return out


def _episode(policy: PolicyRef, seed: int = 1):
    result = run_episode(EpisodeSpec(ENV, seed, policy=policy))
    assert not result.errored, result.error
    return result


def test_training_writes_a_loadable_checkpoint_with_its_demos(act_checkpoint):
    info = CheckpointInfo.read(act_checkpoint)
    assert (info.policy, info.env, info.demos, info.steps) == ("lerobot-act", ENV, 2, 3)
    assert np.isfinite(info.final_loss) and info.demo_frames > 10
    assert (act_checkpoint / "model.safetensors").exists()
    config = json.loads((act_checkpoint / "config.json").read_text())
    assert config["type"] == "act" and config["dim_model"] == 32 and config["chunk_size"] == 10
    dataset = json.loads((act_checkpoint / "demos" / "meta" / "info.json").read_text())
    assert dataset["codebase_version"] == "v3.0" and dataset["total_episodes"] == 2
    assert set(dataset["features"]) >= {"observation.state", "observation.environment_state", "action"}


def test_training_refuses_an_existing_folder_and_unknown_fields(act_checkpoint, tmp_path):
    with pytest.raises(FileExistsError, match="already exists"):
        train_policy("lerobot-act", ENV, act_checkpoint, demos=1, steps=1)
    with pytest.raises(ValueError, match="unknown config field.*dim_modle"):
        train_policy("lerobot-act", ENV, tmp_path / "x", demos=1, steps=1, overrides={"dim_modle": 8})
    assert not (tmp_path / "x").exists()


def test_training_continues_a_checkpoint_on_its_demos_and_records_the_total(act_checkpoint, tmp_path):
    out = tmp_path / "act-5"
    info = train_policy("lerobot-act", ENV, out, demos=2, steps=2, batch_size=8, overrides=TINY_ACT,
                        continue_from=act_checkpoint)
    assert info.steps == 5 and info.demo_frames == CheckpointInfo.read(act_checkpoint).demo_frames
    assert info.continued_from == {"checkpoint": str(act_checkpoint), "steps": 3, "optimizer_state": True}
    assert CheckpointInfo.read(out) == info
    assert (out / "demos" / "meta" / "info.json").read_bytes() == \
        (act_checkpoint / "demos" / "meta" / "info.json").read_bytes()
    start, end = load_file(act_checkpoint / "model.safetensors"), load_file(out / "model.safetensors")
    assert start.keys() == end.keys() and any(not np.array_equal(start[k], end[k]) for k in start)
    without_state = tmp_path / "no-optimizer"
    shutil.copytree(act_checkpoint, without_state)
    (without_state / "optimizer_state.pt").unlink()
    older = train_policy("lerobot-act", ENV, tmp_path / "from-older", demos=2, steps=1, batch_size=8,
                         overrides=TINY_ACT, continue_from=without_state)
    assert older.continued_from["optimizer_state"] is False and older.steps == 4
    reset = train_policy("lerobot-act", ENV, tmp_path / "reset", demos=2, steps=1, batch_size=8, overrides=TINY_ACT,
                         continue_from=act_checkpoint, reset_optimizer=True)
    assert reset.continued_from["optimizer_state"] is False
    reset_weights, older_weights = (load_file(tmp_path / name / "model.safetensors") for name in ("reset", "from-older"))
    assert all(np.array_equal(reset_weights[k], older_weights[k]) for k in reset_weights)  # a fresh optimizer either way
    with pytest.raises(ConfigurationError, match=r"demos 2 \(asked 3\); batch_size 8 \(asked 4\)"):
        train_policy("lerobot-act", ENV, tmp_path / "x", demos=3, steps=1, batch_size=4, overrides=TINY_ACT,
                     continue_from=act_checkpoint)
    assert not (tmp_path / "x").exists()


def test_a_moving_average_of_the_weights_is_saved_and_continued_from_the_raw_weights(diffusion_checkpoint, tmp_path):
    def weights(folder: Path, name: str = "model.safetensors") -> dict[str, np.ndarray]:
        return load_file(folder / name)

    def gap(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
        assert a.keys() == b.keys()
        return max(float(np.abs(a[k] - b[k]).max()) for k in a)

    averaged = tmp_path / "averaged"
    info = train_policy("lerobot-diffusion", ENV, averaged, demos=2, steps=3, batch_size=8, overrides=TINY_DIFFUSION,
                        ema_decay=0.5)
    assert info.ema_decay == 0.5 and CheckpointInfo.read(averaged) == info
    raw = weights(averaged, "training_weights.safetensors")
    assert gap(raw, weights(diffusion_checkpoint)) == 0  # the average leaves the training itself unchanged
    assert gap(weights(averaged), raw) > 0
    assert CheckpointInfo.read(diffusion_checkpoint).ema_decay is None
    assert not (diffusion_checkpoint / "training_weights.safetensors").exists()
    # A continuation trains on from the raw weights; its average starts from the saved (averaged) weights.
    held = train_policy("lerobot-diffusion", ENV, tmp_path / "held", demos=2, steps=1, batch_size=8,
                        overrides=TINY_DIFFUSION, continue_from=averaged, ema_decay=1 - 1e-9)
    assert held.steps == 4
    assert gap(weights(tmp_path / "held"), weights(averaged)) < 1e-6
    plain = train_policy("lerobot-diffusion", ENV, tmp_path / "plain", demos=2, steps=1, batch_size=8,
                         overrides=TINY_DIFFUSION, continue_from=averaged)
    assert plain.ema_decay is None and not (tmp_path / "plain" / "training_weights.safetensors").exists()
    assert gap(weights(tmp_path / "plain"), weights(tmp_path / "held", "training_weights.safetensors")) == 0
    at_raw = tmp_path / "at-raw"  # the same checkpoint holding its raw weights, as one without an average would
    shutil.copytree(averaged, at_raw)
    (at_raw / "training_weights.safetensors").replace(at_raw / "model.safetensors")
    train_policy("lerobot-diffusion", ENV, tmp_path / "from-raw", demos=2, steps=1, batch_size=8,
                 overrides=TINY_DIFFUSION, continue_from=at_raw)
    assert gap(weights(tmp_path / "plain"), weights(tmp_path / "from-raw")) == 0
    # From a checkpoint without an average, the average starts at its weights.
    started = train_policy("lerobot-diffusion", ENV, tmp_path / "started", demos=2, steps=1, batch_size=8,
                           overrides=TINY_DIFFUSION, continue_from=diffusion_checkpoint, ema_decay=1 - 1e-9)
    assert started.ema_decay == 1 - 1e-9
    assert gap(weights(tmp_path / "started"), weights(diffusion_checkpoint)) < 1e-6
    for decay in (0.0, 1.0):
        with pytest.raises(ConfigurationError, match="ema_decay must lie in"):
            train_policy("lerobot-diffusion", ENV, tmp_path / "x", demos=2, steps=1, overrides=TINY_DIFFUSION,
                         ema_decay=decay)
    assert not (tmp_path / "x").exists()


def test_chunked_act_holds_the_call_embeddings_over_its_steps(act_checkpoint):
    result = _episode(PolicyRef("lerobot-act", str(act_checkpoint), (("temporal_ensemble_coeff", None),)))
    h, T = result.exec_horizon, result.length
    assert h == 5 and T > h
    records = result.records
    assert records["state_emb"].shape == (T, 32) and records["action_emb"].shape == (T, 32)
    assert "sampled_chunks" not in records
    assert np.array_equal(records["latent"], records["action_emb"])
    assert all(np.isfinite(values).all() for values in records.values())
    calls = records["state_emb"][::h]
    assert np.array_equal(records["state_emb"][:h], np.repeat(calls[:1], h, axis=0))  # held over a call
    assert not np.allclose(calls[0], calls[1])  # a new observation at the next call
    assert not np.allclose(records["action_emb"][0], records["action_emb"][1])  # one feature per chunk position
    assert result.embedding_rate["state_emb"] == "per call (held over exec_horizon=5 steps)"


def test_act_ensembles_a_call_per_step_with_per_step_embeddings(act_checkpoint):
    result = run_episode(EpisodeSpec(ENV, 1, policy=PolicyRef("lerobot-act", str(act_checkpoint),
                                                              (("record_chunk", True),)), max_steps=30))
    assert not result.errored, result.error
    records, T = result.records, result.length
    assert result.exec_horizon == 1 and T == 30
    assert result.embedding_rate["action_emb"].startswith("per step: decoder feature at position 0")
    moved = _observation_changed(result)
    assert moved.sum() > T // 2
    for name in ("state_emb", "action_emb"):
        assert all(np.any(records[name][t] != records[name][t - 1]) for t in np.flatnonzero(moved)), name
    chunks = records["sampled_chunks"][:, 0]  # (T, H, A): each step's own predicted chunk
    assert chunks.shape == (T, 10, 4)
    assert np.array_equal(records["latent"], records["action_emb"])
    for t in (0, 1, 2, 12, 29):  # 12 and 29 average the full window of H = 10 overlapping predictions
        calls = np.arange(max(0, t - 9), t + 1)  # oldest first: weight exp(-0.01 i), i = 0 the oldest
        weights = np.exp(-0.01 * np.arange(len(calls)))
        expected = (weights[:, None] * chunks[calls, t - calls]).sum(axis=0) / weights.sum()
        assert np.allclose(result.actions[t], expected, atol=1e-5), t
    assert not np.allclose(result.actions[2], chunks[2, 0])  # an ensemble, not the latest chunk's first action


def test_act_ensembling_refuses_a_chunked_exec_horizon(act_checkpoint):
    with pytest.raises(ValueError, match="exec_horizon=5 needs chunked execution"):
        harness.make_policy("lerobot-act", checkpoint=act_checkpoint, exec_horizon=5)
    chunked = harness.make_policy("lerobot-act", checkpoint=act_checkpoint, exec_horizon=3,
                                  temporal_ensemble_coeff=None)
    assert chunked.exec_horizon == 3


def test_act_is_deterministic_and_checks_the_env(act_checkpoint):
    policy = PolicyRef("lerobot-act", str(act_checkpoint))
    assert np.array_equal(_episode(policy).actions, _episode(policy).actions)
    with pytest.raises(ValueError, match="observation.environment_state.*expects shape"):
        harness.make_policy("lerobot-act", checkpoint=act_checkpoint, env=harness.make_env("pybullet:stack_cube"))
    with pytest.raises(ValueError, match="is a lerobot-act checkpoint, not lerobot-diffusion"):
        harness.make_policy("lerobot-diffusion", checkpoint=act_checkpoint)


def test_diffusion_samples_chunks_per_call(diffusion_checkpoint):
    result = _episode(PolicyRef("lerobot-diffusion", str(diffusion_checkpoint), (("samples", 4),)))
    h, T = result.exec_horizon, result.length
    chunks = result.records["sampled_chunks"]
    assert h == 4 and chunks.shape == (T, 4, 7, 4)  # H = horizon - n_obs_steps + 1
    assert result.records["action_emb"].shape == (T, 16)  # down_dims[0]
    assert result.records["state_emb"].shape == (T, 2 * (25 + 10))  # global_cond: 2 observation steps
    assert all(np.isfinite(values).all() for values in result.records.values())
    for start in range(0, T, h):
        end = min(start + h, T)
        assert (chunks[start:end] == chunks[start]).all()
        assert np.array_equal(result.actions[start:end], chunks[start, 0, :end - start])
    assert not np.array_equal(chunks[0], chunks[h])
    assert chunks[0].std(axis=0).mean() > 0  # N distinct samples
    again = _episode(PolicyRef("lerobot-diffusion", str(diffusion_checkpoint), (("samples", 4),)))
    assert np.array_equal(result.actions, again.actions)  # noise seeded by the episode seed
    other = _episode(PolicyRef("lerobot-diffusion", str(diffusion_checkpoint), (("samples", 4),)), seed=2)
    assert not np.array_equal(result.records["sampled_chunks"][0], other.records["sampled_chunks"][0])


def test_diffusion_encodes_the_observation_history_at_every_step(diffusion_checkpoint):
    result = run_episode(EpisodeSpec(ENV, 1, policy=PolicyRef("lerobot-diffusion", str(diffusion_checkpoint),
                                                              (("samples", 2),)), max_steps=20))
    assert not result.errored, result.error
    state, h = result.records["state_emb"], result.exec_horizon
    assert h == 4 and result.embedding_rate["state_emb"] == "per step: global_cond of the step's observation history"
    moved = _observation_changed(result)
    assert moved.sum() > result.length // 2
    assert all(np.any(state[t] != state[t - 1]) for t in np.flatnonzero(moved))
    frame = state.shape[1] // 2  # global_cond = (previous frame, current frame), each normalised state + env_state
    assert np.array_equal(state[1:, :frame], state[:-1, frame:])  # the previous step's current frame
    assert np.array_equal(state[0, :frame], state[0, frame:])  # the first observation stands in for the past
    action = result.records["action_emb"]
    assert not np.array_equal(action[0], action[1])  # the executed position of the call's last denoising pass


def test_collected_meta_records_embedding_rate_and_checkpoint_hash(act_checkpoint, diffusion_checkpoint, tmp_path):
    store = RolloutStore(tmp_path / "store", create=True)
    for policy in (PolicyRef("lerobot-act", str(act_checkpoint)), PolicyRef("scripted")):
        job = plan(ENV, policy, episodes=1, max_steps=8)[0]
        result = pickle.loads(pickle.dumps(run_episode(job.spec)))  # as it comes back from a worker process
        store.append(to_rollout(job, policy, result))
    act, scripted = (store.read().filter(policy=name)[0] for name in ("lerobot-act:act", "scripted"))
    assert act.meta["embedding_rate"] == {
        "state_emb": "per step: encoder output of the step's own call",
        "action_emb": "per step: decoder feature at position 0 of the step's own call (temporal ensembling, m=0.01)"}
    assert embedding_rate(scripted.meta) == "per step" and embedding_rate({}) == "unrecorded"
    assert scripted.meta["checkpoint_sha256"] is None
    digest = act.meta["checkpoint_sha256"]
    assert len(digest) == 64 and digest == checkpoint_sha256(str(act_checkpoint))
    copy = shutil.copytree(act_checkpoint, tmp_path / "act-copy")
    assert checkpoint_sha256(str(copy)) == digest  # the content, not the path
    assert checkpoint_sha256(str(diffusion_checkpoint)) != digest


class _Offset:
    """A policy acting as ``policy`` does plus ``offset``."""

    def __init__(self, policy, offset: np.ndarray) -> None:
        self.policy, self.offset = policy, offset

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)

    def act(self, obs):
        return np.asarray(self.policy.act(obs), np.float64) + self.offset


def test_policy_fit_check_finds_no_error_in_the_expert_on_its_own_demos(act_checkpoint):
    """benchmarks/suites/policy_fit_check.py reads a checkpoint's demos back in step order, with the observation
    keys the policy acts on: the scripted expert, fed its own demos, repeats their actions (error 0); an action
    one standard deviation off in every dimension scores 1; the expert does not drift from itself."""
    check = suite_script("policy_fit_check")
    dataset = check.demo_dataset(act_checkpoint)
    demos = check.demo_episodes(dataset, 5)
    assert len(demos) == 2 and all(len(actions) == len(demo["state"]) for demo, actions in demos)
    scale = check.action_scale(dataset)
    env = EpisodeSpec(ENV, 0).make_env()
    expert = expert_policy(env)
    for demo in demos:
        assert check.action_error(expert, demo, 0, scale) < 1e-10
        assert np.isclose(check.action_error(_Offset(expert, scale), demo, 0, scale), 1.0)
    observations, actions = demos[0]
    one_step_late = ({key: values[:-1] for key, values in observations.items()}, actions[1:])
    assert check.action_error(expert, one_step_late, 0, scale) > 1e-4
    run = run_episode(EpisodeSpec(ENV, 3), env=env)
    env.close()
    assert check.drift(run, run, [0, 10, 10_000])[:2] == [0.0, 0.0]
    assert np.isnan(check.drift(run, run, [10_000])[0])


def _observation_changed(result) -> np.ndarray:
    """Per step, whether the observation differs from the previous step's (False at step 0)."""
    obs = np.concatenate([result.observations["state"], result.observations["env_state"]], axis=1)
    return np.concatenate([[False], np.any(obs[1:] != obs[:-1], axis=1)])


def test_scripted_without_noise_is_the_expert_and_noise_is_seeded():
    expert = run_episode(EpisodeSpec(ENV, 4))
    clean = _episode(PolicyRef("scripted"), seed=4)
    assert np.array_equal(clean.actions, expert.actions)
    assert np.array_equal(clean.records["action_emb"], clean.actions)
    noisy = _episode(PolicyRef("scripted", options=(("noise", 0.3),)), seed=4)
    assert not np.array_equal(noisy.actions[0], expert.actions[0])
    assert np.abs(noisy.actions).max() <= 1.0
    assert np.array_equal(noisy.actions, _episode(PolicyRef("scripted", options=(("noise", 0.3),)), seed=4).actions)


def test_scripted_identity_encoder_units():
    result = _episode(PolicyRef("scripted"), seed=0)
    state = result.records["state_emb"]
    obs = np.concatenate([result.observations["state"], result.observations["env_state"]], axis=1)
    assert state.shape == obs.shape and result.exec_horizon == 1
    assert np.allclose(state[:, 21:25], obs[:, 21:25])  # the TCP quaternion is kept as is
    assert np.allclose(state[:, 18:21], (obs[:, 18:21] - [0.615, 0, 0]) / 0.2, atol=1e-6)  # TCP position
    assert np.abs(state).max() < 5


@pytest.mark.parametrize("policy_id, overrides, state_dim", [("lerobot-act", TINY_ACT, 32),
                                                              ("lerobot-diffusion", TINY_DIFFUSION, 64)])
def test_image_policies_train_and_act_on_rendered_observations(tmp_path, policy_id, overrides, state_dim):
    train_policy(policy_id, ENV, tmp_path / "ckpt", demos=1, steps=2, batch_size=4, obs_mode="rgb",
                 overrides=overrides)
    config = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert "observation.image" in config["input_features"]
    assert "observation.environment_state" not in config["input_features"]
    options = (("samples", 2),) if policy_id == "lerobot-diffusion" else ()
    result = run_episode(EpisodeSpec(ENV, 0, policy=PolicyRef(policy_id, str(tmp_path / "ckpt"), options),
                                     env_options={"obs_mode": "rgb"}, max_steps=12))
    assert not result.errored, result.error
    assert result.records["state_emb"].shape == (12, state_dim)  # ACT: pooled encoder; Diffusion: rgb_encoder
    assert all(np.isfinite(values).all() for values in result.records.values())


@pytest.mark.parametrize("policy_id, overrides", [("lerobot-act", TINY_ACT), ("lerobot-diffusion", TINY_DIFFUSION)])
def test_policies_train_on_aloha_demos_and_act_in_joint_space(tmp_path, policy_id, overrides):
    env_id = "aloha:transfer_cube"
    train_policy(policy_id, env_id, tmp_path / "ckpt", demos=1, steps=2, batch_size=4, overrides=overrides)
    dataset = json.loads((tmp_path / "ckpt" / "demos" / "meta" / "info.json").read_text())
    features = dataset["features"]
    assert features["action"]["shape"] == [14] and features["observation.state"]["shape"] == [14]
    assert dataset["fps"] == 50 and dataset["total_frames"] > 100  # one expert episode of the 400-step task
    options = (("samples", 2),) if policy_id == "lerobot-diffusion" else ()
    result = run_episode(EpisodeSpec(env_id, 0, policy=PolicyRef(policy_id, str(tmp_path / "ckpt"), options),
                                     max_steps=12))
    assert not result.errored, result.error
    assert result.actions.shape == (12, 14) and result.records["action_emb"].shape[0] == 12
    assert all(np.isfinite(values).all() for values in result.records.values())


def test_a_multitask_policy_trains_on_several_envs_and_acts_in_each(tmp_path):
    """One dataset of two Meta-World tasks' demos (their task strings the env ids); the policy tells them apart
    only through env_state's task one-hot, and runs in both (and in a task it never saw)."""
    envs = ["metaworld:reach-v3", "metaworld:drawer-close-v3"]
    out = tmp_path / "act-multitask"
    info = train_policy("lerobot-act", envs, out, demos=2, steps=3, batch_size=8, overrides=TINY_ACT)
    assert CheckpointInfo.read(out).envs == envs and info.demos == 4
    dataset = json.loads((out / "demos" / "meta" / "info.json").read_text())
    assert dataset["total_episodes"] == 4 and dataset["total_tasks"] == 2 and dataset["fps"] == 80
    for env_id in [*envs, "metaworld:door-open-v3"]:
        result = run_episode(EpisodeSpec(env_id, 5, policy=PolicyRef("lerobot-act", str(out)), max_steps=6))
        assert not result.errored, result.error
        assert result.actions.shape == (6, 4) and result.records["state_emb"].shape == (6, 32)


def test_a_multitask_dataset_needs_one_layout(tmp_path):
    with pytest.raises(ValueError, match=r"the envs run at different control rates \{'metaworld:reach-v3': 80, "
                                         r"'pybullet:pick_cube': 20\}"):
        train_policy("lerobot-act", ["metaworld:reach-v3", ENV], tmp_path / "mixed", demos=1, steps=1,
                     overrides=TINY_ACT)
    assert not (tmp_path / "mixed").exists()


def test_a_terminated_training_leaves_no_staging_folder(tmp_path):
    tiny = [f"--set={key}={json.dumps(value)}" for key, value in TINY_ACT.items()]
    command = [str(Path(sys.executable).with_name("failbench")), "train-policy", "--policy", "lerobot-act",
               "--env", ENV, "--demos", "1", "--steps", "1000000", "--batch-size", "4", *tiny,
               "--out", str(tmp_path / "ckpt")]
    training = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=dict(os.environ, COLUMNS="200"))
    deadline = time.monotonic() + 120
    while not any(tmp_path.glob(".ckpt.*.partial/demos/meta/info.json")) and time.monotonic() < deadline:
        assert training.poll() is None, training.stdout.read()
        time.sleep(0.2)
    assert any(tmp_path.glob(".ckpt.*.partial/demos/meta/info.json")), "the demonstrations were never written"
    training.send_signal(signal.SIGTERM)
    assert training.wait(timeout=60) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []  # neither a checkpoint nor a staging folder
