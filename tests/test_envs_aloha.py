"""ALOHA environments: both tasks step offline under their convention, the experts succeed, injections are
labelled, episodes repeat, and a crashing worker errors only its own episode.

Each task's env is built once per module and reset per test. The full 20-seed expert check is slow-marked.
"""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import harness
from harness.collect import EpisodePool, EpisodeSpec, expert_policy, run_episode
from plugins.envs.aloha_convention import ARM_HIGH, ARM_LOW, GRIPPER_DIMS, joint_command, normalized_action
from plugins.envs.aloha_sim import SUCCESS_REWARD
from plugins.envs.tasks import ALOHA_STATE_LAYOUT, FAMILIES, TASKS
from tests.helpers import EnvCache

TASK_IDS = [spec.env_id for spec in TASKS if spec.simulator == "aloha"]
TRANSFER, INSERTION = "aloha:transfer_cube", "aloha:insertion"
_ENVS = EnvCache()


def _env(env_id: str, obs_mode: str = "state"):
    return _ENVS.get(env_id, **({"obs_mode": "rgb", "image_size": (96, 128)} if obs_mode == "rgb" else {}))


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    _ENVS.close()


def _run(env, seed: int, inject=None, randomize=None):
    """The expert's episode: observations seen, true ``agent_pos``, main-object positions, actions, infos."""
    expert = env.make_expert()
    obs, info = env.reset(seed=seed, options={"inject": inject, "randomize": randomize})
    expert.reset(seed)
    seen, qpos, objects, actions, infos = [obs], [env.sim.robot_state()["qpos"]], [], [], [info]
    objects.append(next(iter(env.sim.task_state().values())))
    while True:
        actions.append(expert.act(obs))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        seen.append(obs)
        qpos.append(env.sim.robot_state()["qpos"])
        objects.append(next(iter(env.sim.task_state().values())))
        infos.append(info)
        if terminated or truncated:
            return seen, np.array(qpos), np.array(objects), np.array(actions), infos


@pytest.fixture(scope="module")
def clean():
    return _run(_env(TRANSFER), seed=3)


def test_both_tasks_are_registered_with_their_catalogue_entries():
    assert set(TASK_IDS) == {TRANSFER, INSERTION} and set(TASK_IDS) <= set(harness.registered("envs"))
    assert all(spec.max_steps == 400 and spec.embodiment.name == "aloha" for spec in TASKS if spec.simulator == "aloha")


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_each_task_steps_under_the_aloha_convention(env_id):
    env = _env(env_id)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"state", "env_state"} and obs["state"].shape == (14,) and env.state_layout == ALOHA_STATE_LAYOUT
    assert obs["env_state"].shape == (sum(size for _, size in FAMILIES[env.task.family].env_state),)
    assert env.action_space.shape == (14,) and env.max_steps == 400 and env.metadata["render_fps"] == 50
    assert info["success"] is False and info["failure_mode"] == "none" and info["failure_onset"] is None
    hold = normalized_action(obs["state"])
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(hold)
        assert obs in env.observation_space and isinstance(reward, float) and not (terminated or truncated)
    parts = env.split_observation(obs)
    main = "cube" if env.task.family == "transfer_cube" else "peg"
    assert 0.35 < parts[f"{main}_pos"][1] < 0.65 and abs(np.linalg.norm(parts[f"{main}_quat"]) - 1) < 1e-4
    assert np.abs(obs["state"] - env.reset(seed=1)[0]["state"]).max() < 0.02  # holding still stays still


def test_actions_map_onto_the_joint_ranges_of_the_model():
    sim = _env(TRANSFER).sim
    ranges = sim.physics.model.actuator_ctrlrange
    arm = [a for a in range(sim.physics.model.nu) if not sim.physics.model.id2name(
        sim.physics.model.actuator_trnid[a, 0], "joint").endswith("finger")]
    assert np.allclose(ranges[arm][:6], np.column_stack([ARM_LOW, ARM_HIGH]))
    action = np.linspace(-1, 1, 14).astype(np.float32)
    command = joint_command(action)
    assert np.allclose(command[:6], ARM_LOW + (action[:6] + 1) / 2 * (ARM_HIGH - ARM_LOW))
    assert list(command[list(GRIPPER_DIMS)]) == pytest.approx([(action[6] + 1) / 2, 1.0])
    assert np.allclose(normalized_action(command), action, atol=1e-6)
    with pytest.raises(ValueError, match=r"aloha:transfer_cube: unknown control 'ee_delta_pos'; .*'joint_pos'"):
        harness.make_env(TRANSFER, seed=0, control="ee_delta_pos")
    with pytest.raises(ValueError, match=r"takes actions of shape \(14,\)"):
        _env(TRANSFER).step(np.zeros(4))


def test_success_is_reward_four_and_ends_the_episode(clean):
    _, _, _, _, infos = clean
    env = _env(TRANSFER)
    assert infos[-1]["success"] and not any(info["success"] for info in infos[:-1])
    assert env.sim._task.get_reward(env.sim.physics) == SUCCESS_REWARD and len(infos) - 1 < env.max_steps


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_expert_succeeds_on_a_few_seeds(env_id):
    assert all(_run(_env(env_id), seed)[4][-1]["success"] for seed in range(2))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_expert_succeeds_on_90_percent_of_20_seeds(env_id):
    outcomes = [_run(_env(env_id), seed)[4][-1]["success"] for seed in range(20)]
    print(f"\n{env_id}: expert success {sum(outcomes)}/20")
    assert sum(outcomes) >= 18, outcomes


def test_rgb_is_the_top_camera_only_and_state_mode_renders_nothing():
    calls: list[object] = []

    def counting(env):
        real = env.sim.physics.render

        def render(*args, **kwargs):
            calls.append(kwargs.get("camera_id"))
            return real(*args, **kwargs)
        env.sim.physics.render = render

    rgb = _env(TRANSFER, "rgb")
    counting(rgb)
    obs, _ = rgb.reset(seed=0)
    for _ in range(3):
        obs, *_ = rgb.step(normalized_action(obs["state"]))
    assert obs["rgb"].shape == (96, 128, 3) and obs["rgb"].dtype == np.uint8 and obs["rgb"].std() > 5
    top = rgb.sim.physics.model.name2id("top", "camera")
    assert calls == [top] * 4
    calls.clear()
    state = _env(TRANSFER)
    counting(state)
    obs, _ = state.reset(seed=0)
    state.step(normalized_action(obs["state"]))
    assert calls == []
    del state.sim.physics.render, rgb.sim.physics.render


# -- injections --------------------------------------------------------------------------------
def _labels(infos) -> tuple[str, int | None]:
    return infos[-1]["failure_mode"], infos[-1]["failure_onset"]


def _lift_step(clean) -> int:
    """The first step at which the right gripper has lifted the cube in the clean episode (it spawns in the air)."""
    settled = 20
    return settled + int(np.argmax(clean[2][settled:, 2] > 0.03))


def test_knock_moves_the_cube_once_and_the_episode_fails(clean):
    _, _, objects, _, infos = _run(_env(TRANSFER), 3, "knock:onset=40")
    assert _labels(infos) == ("knock", 40) and not infos[-1]["success"]
    jump = np.linalg.norm(objects[41, :2] - objects[40, :2])
    assert jump == pytest.approx(0.08, abs=0.01) and np.allclose(objects[:41], clean[2][:41])


def test_drop_opens_the_grippers_once_the_cube_is_held(clean):
    _, qpos, objects, _, infos = _run(_env(TRANSFER), 3, "drop:onset=100")
    mode, onset = _labels(infos)
    assert mode == "drop" and onset >= 100 and not infos[-1]["success"]
    assert objects[-1][2] < 0.03 and qpos[-1][13] > 0.5  # the cube is back on the table, the right gripper open


@pytest.mark.parametrize("variant", ["ignore", "slip"])
def test_phantom_grasp_never_holds_the_cube(clean, variant):
    _, qpos, objects, _, infos = _run(_env(TRANSFER), 3, f"phantom_grasp:variant={variant}:magnitude=1.0")
    mode, onset = _labels(infos)
    assert mode == "phantom_grasp" and not infos[-1]["success"] and objects[-1][2] < 0.03
    if variant == "ignore":
        assert onset == 0 and (qpos[20:, list(GRIPPER_DIMS)] > 0.5).all()  # the grippers opened and stayed open
    else:
        assert onset is not None and 130 < onset <= _lift_step(clean)  # the gripper closes from step 130 on


def test_freeze_holds_both_arms_at_their_onset_pose(clean):
    _, qpos, _, _, infos = _run(_env(TRANSFER), 3, "freeze:onset=60:duration=40")
    assert _labels(infos) == ("freeze", 60)
    arms = [d for d in range(14) if d not in GRIPPER_DIMS]
    frozen = np.abs(np.diff(qpos[70:100, arms], axis=0)).max()
    assert frozen < 0.2 * np.abs(np.diff(clean[1][70:100, arms], axis=0)).max()


def test_drift_and_observation_modes_are_labelled_from_their_onset(clean):
    _, qpos, _, _, infos = _run(_env(TRANSFER), 3, "drift:onset=20:magnitude=0.05")
    assert _labels(infos) == ("drift", 20) and np.allclose(qpos[:21], clean[1][:21])
    assert np.abs(qpos[60] - clean[1][60]).max() > 0.05
    seen, qpos, _, _, infos = _run(_env(TRANSFER), 3, "obs_noise:onset=10,obs_delay:onset=30:magnitude=2")
    assert _labels(infos) == ("obs_noise+obs_delay", 10)
    assert np.abs(seen[10]["state"] - qpos[10]).max() > 1e-3 and np.abs(seen[9]["state"] - qpos[9]).max() < 1e-6


def test_visual_shift_changes_the_top_camera_image():
    env = _env(TRANSFER, "rgb")
    shifted, info = env.reset(seed=0, options={"inject": "visual_shift:onset=0"})
    assert (info["failure_mode"], info["failure_onset"]) == ("visual_shift", 0)
    plain, _ = env.reset(seed=0)
    assert not np.array_equal(shifted["rgb"], plain["rgb"]) and np.array_equal(shifted["state"], plain["state"])
    with pytest.raises(ValueError, match="visual_shift alters camera images"):
        _env(TRANSFER).reset(seed=0, options={"inject": "visual_shift"})


# -- determinism, randomisation, crash isolation -------------------------------------------------
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_same_seed_injection_and_randomisation_give_an_identical_trajectory(env_id):
    env = _env(env_id)

    def trajectory(seed: int) -> np.ndarray:
        seen, _, _, actions, _ = _run(env, seed, "drift:onset=30:magnitude=0.02",
                                      {"friction": (0.5, 1.5), "object_mass": (0.5, 2.0), "object_shift": 0.02})
        return np.concatenate([np.array([np.concatenate([o["state"], o["env_state"]]) for o in seen[:-1]]),
                               actions], axis=1)

    first = trajectory(4)
    trajectory(5)  # another episode in between must not leak into the next one
    assert np.array_equal(first, trajectory(4))
    assert not np.array_equal(first[0], trajectory(5)[0])


def test_randomisation_is_applied_per_episode_and_undone_after():
    env = _env(TRANSFER)
    model, body = env.sim.physics.model, env.sim.physics.model.name2id("box", "body")
    plain, _ = env.reset(seed=2)
    nominal = float(model.body_mass[body])
    obs, _ = env.reset(seed=2, options={"randomize": {"object_mass": (2.0, 2.0), "object_shift": 0.05}})
    assert model.body_mass[body] == pytest.approx(2 * nominal)
    assert 0 < np.abs(obs["env_state"][:2] - plain["env_state"][:2]).max() <= 0.05
    env.reset(seed=2)
    assert model.body_mass[body] == pytest.approx(nominal)


def _crashing(env):
    """The expert, except that its process kills itself on the third action."""
    expert, steps = expert_policy(env), [0]

    class Crashing:
        def reset(self, seed: int) -> None:
            expert.reset(seed)

        def act(self, obs):
            steps[0] += 1
            if steps[0] == 3:
                os.kill(os.getpid(), signal.SIGKILL)
            return expert.act(obs)

    return Crashing()


def test_a_worker_crash_errors_only_its_episode_and_results_match_in_process():
    specs = [EpisodeSpec(TRANSFER, 0, inject="knock:onset=30"), EpisodeSpec(TRANSFER, 1, policy=_crashing),
             EpisodeSpec(TRANSFER, 2)]
    with EpisodePool(1, timeout_s=120) as pool:
        results = pool.run(specs)
        assert pool.restarts == 1
    assert [r.errored for r in results] == [False, True, False]
    assert results[1].error_kind == "crash" and "SIGKILL" in results[1].error
    assert results[0].failure_mode == "knock" and results[0].failure_onset == 30 and results[2].success
    local = run_episode(specs[0])
    assert np.array_equal(local.actions, results[0].actions)
    assert np.array_equal(local.observations["env_state"], results[0].observations["env_state"])
