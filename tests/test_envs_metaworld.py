"""Meta-World environments: the pinned package works beside the lock's MuJoCo, all 50 tasks step offline under
failbench's convention, experts succeed, injections are labelled, episodes repeat, an instability errors only
its episode.

Envs are built once per module (about a second each). The 20-seed check of all 50 experts is slow-marked.
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import numpy as np
import pytest

import harness
from harness.collect import EpisodeSpec, run_episode
from plugins.envs import metaworld_tasks
from plugins.envs.tasks import FAMILIES, METAWORLD_ENV_STATE, SAWYER_STATE_LAYOUT, TASKS
from tests.helpers import EnvCache

ROOT = Path(__file__).resolve().parents[1]
TASK_IDS = [spec.env_id for spec in TASKS if spec.simulator == "metaworld"]
PICK, DRAWER = "metaworld:pick-place-v3", "metaworld:drawer-close-v3"
#: Tasks whose expert, in 20 seeds, succeeds less than 80% of the time (listed in the README; left out of demos).
WEAK_EXPERTS: frozenset[str] = frozenset()
_ENVS = EnvCache()


def _env(env_id: str, **options):
    return _ENVS.get(env_id, **options)


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    _ENVS.close()


def _run(env, seed: int, inject=None, randomize=None):
    """The expert's episode: the observations seen, the true object positions, the actions and the infos."""
    expert = env.make_expert()
    obs, info = env.reset(seed=seed, options={"inject": inject, "randomize": randomize})
    expert.reset(seed)
    seen, objects, actions, infos = [obs], [env.sim.task_state()["object_pos"].copy()], [], [info]
    while True:
        actions.append(expert.act(obs))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        seen.append(obs)
        objects.append(env.sim.task_state()["object_pos"].copy())
        infos.append(info)
        if terminated or truncated:
            return seen, np.array(objects), np.array(actions), infos


@pytest.fixture(scope="module")
def clean():
    return _run(_env(PICK), seed=3)


# -- the package and the catalogue ----------------------------------------------------------------
def _locked(name: str) -> str:
    text = (ROOT / "requirements.lock").read_text() + (ROOT / "requirements-nodeps.lock").read_text()
    return re.search(rf"^{re.escape(name)}==(\S+)$", text, re.MULTILINE).group(1)


def test_metaworld_runs_beside_the_locked_mujoco_that_it_does_not_declare():
    """metaworld declares mujoco==3.3.0; the lock keeps 3.8.1 for gym-aloha and dm_control. This fails when the
    installed pair stops being the locked one or stops simulating."""
    assert importlib.metadata.version("metaworld") == _locked("metaworld")
    assert importlib.metadata.version("mujoco") == _locked("mujoco")
    assert any(re.fullmatch(r"mujoco==3\.3\.0", r) for r in importlib.metadata.requires("metaworld"))
    assert _run(_env(PICK), seed=0)[3][-1]["success"]


def test_the_catalogue_lists_the_installed_tasks_and_splits():
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS, ML10_V3, ML45_V3, MT10_V3
    from metaworld.policies import ENV_POLICY_MAP

    assert metaworld_tasks.TASK_NAMES == tuple(ALL_V3_ENVIRONMENTS) and set(ENV_POLICY_MAP) == set(ALL_V3_ENVIRONMENTS)
    assert metaworld_tasks.ML10_TRAIN == tuple(ML10_V3["train"]) and metaworld_tasks.ML10_TEST == tuple(ML10_V3["test"])
    assert metaworld_tasks.MT10 == tuple(MT10_V3) and metaworld_tasks.ML45_TEST == tuple(ML45_V3["test"])
    assert len(TASK_IDS) == 50 and set(TASK_IDS) <= set(harness.registered("envs"))
    assert all(spec.max_steps == 500 and spec.embodiment.name == "sawyer" for spec in TASKS
               if spec.simulator == "metaworld")
    # Meta-World's push, reach, ... are families of their own: the Panda's keep their embodiment and layout
    robots = {"maniskill": "panda", "pybullet": "panda", "aloha": "aloha", "metaworld": "sawyer"}
    assert all(spec.embodiment.name == robots[spec.simulator] for spec in TASKS)
    assert FAMILIES["push"].env_state != METAWORLD_ENV_STATE and FAMILIES["metaworld/push"].embodiment == "sawyer"


def test_failbench_list_envs_shows_the_50_tasks():
    from typer.testing import CliRunner

    from harness.cli import app

    result = CliRunner().invoke(app, ["list", "envs"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert len(set(re.findall(r"metaworld:[a-z-]+-v3", result.output))) == 50


# -- the convention --------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_every_task_steps_offline_under_the_convention(env_id):
    env = harness.make_env(env_id, seed=0)
    try:
        obs, info = env.reset(seed=1)
        assert set(obs) == {"state", "env_state"} and env.state_layout == SAWYER_STATE_LAYOUT
        assert obs["state"].shape == (4,) and obs["env_state"].shape == (sum(s for _, s in METAWORLD_ENV_STATE),)
        assert env.action_space.shape == (4,) and env.max_steps == 500 and env.metadata["render_fps"] == 80
        assert info["success"] is False and info["failure_mode"] == "none"
        parts = env.split_observation(obs)
        assert parts["task_onehot"].sum() == 1 and parts["task_onehot"][
            metaworld_tasks.TASK_NAMES.index(env.task.name)] == 1
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(np.array([0.3, 0.0, 0.3, 1.0], np.float32))
            assert obs in env.observation_space and isinstance(reward, float) and not truncated
        norm = np.linalg.norm(parts["object_quat"])  # zero where Meta-World gives the object no orientation
        assert abs(norm - 1) < 1e-4 or norm == 0
    finally:
        env.close()


def test_actions_move_the_hand_and_the_gripper_follows_failbench_sign():
    env = _env(PICK)
    obs, _ = env.reset(seed=0)
    start = env.split_observation(obs)
    for _ in range(10):
        obs, *_ = env.step(np.array([1.0, 0.0, 0.0, -1.0], np.float32))  # +x at full scale, gripper closed
    moved = env.split_observation(obs)
    assert 0.03 < moved["hand_pos"][0] - start["hand_pos"][0] <= 0.1  # at most 1 cm per step
    assert moved["gripper"][0] < start["gripper"][0] - 0.2  # -1 closes
    for _ in range(10):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))
    assert env.split_observation(obs)["gripper"][0] > moved["gripper"][0] + 0.03  # +1 opens (more slowly)


def test_success_is_metaworlds_own_and_ends_the_episode(clean):
    _, _, _, infos = clean
    env = _env(PICK)
    assert infos[-1]["success"] and not any(info["success"] for info in infos[:-1])
    assert len(infos) - 1 < env.max_steps and env.sim.env.evaluate_state(env.sim._obs, np.zeros(4))[1]["success"]


@pytest.mark.parametrize("env_id", [PICK, DRAWER, "metaworld:reach-v3", "metaworld:door-open-v3"])
def test_expert_succeeds_on_a_few_seeds(env_id):
    assert all(_run(_env(env_id), seed)[3][-1]["success"] for seed in range(3))


def expert_success(env_id: str, seeds: int = 20) -> int:
    """How many of ``seeds`` expert episodes (seeds 0..seeds-1) succeed on ``env_id``."""
    return sum(_run(_env(env_id), seed)[3][-1]["success"] for seed in range(seeds))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", TASK_IDS)
def test_every_expert_succeeds_on_80_percent_of_20_seeds(env_id):
    wins = expert_success(env_id)
    print(f"\n{env_id}: expert success {wins}/20")
    assert (wins >= 16) == (env_id not in WEAK_EXPERTS), wins


def test_rgb_renders_the_corner_camera():
    env = _env(PICK, obs_mode="rgb", image_size=(64, 80))
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(4, np.float32))
    assert obs["rgb"].shape == (64, 80, 3) and obs["rgb"].dtype == np.uint8 and obs["rgb"].std() > 5
    shifted, _ = env.reset(seed=0, options={"inject": "visual_shift:onset=0"})
    plain, _ = env.reset(seed=0)
    assert not np.array_equal(shifted["rgb"], plain["rgb"]) and np.array_equal(shifted["state"], plain["state"])


# -- injections --------------------------------------------------------------------------------
def _labels(infos) -> tuple[str, int | None]:
    return infos[-1]["failure_mode"], infos[-1]["failure_onset"]


def test_knock_moves_a_free_object_once_and_a_hinged_one_cannot_be_knocked(clean):
    _, objects, _, infos = _run(_env(PICK), 3, "knock:onset=10:magnitude=0.1")
    assert _labels(infos) == ("knock", 10)
    assert np.linalg.norm(objects[11, :2] - objects[10, :2]) == pytest.approx(0.1, abs=0.01)
    assert np.allclose(objects[:11], clean[1][:11])
    env = _env(DRAWER)
    env.reset(seed=0, options={"inject": "knock:onset=0"})
    with pytest.raises(ValueError, match=r"metaworld:drawer-close-v3: the main object .* cannot be knocked"):
        env.step(np.zeros(4, np.float32))


def test_drop_opens_the_gripper_once_the_object_is_held(clean):
    _, objects, actions, infos = _run(_env(PICK), 3, "drop:onset=1")
    mode, onset = _labels(infos)
    grasped = next(t for t, o in enumerate(clean[1]) if o[2] > clean[1][0][2] + 0.01)  # lifted in the clean run
    assert mode == "drop" and onset is not None and onset <= grasped and not infos[-1]["success"]
    assert objects[-1][2] < clean[1][0][2] + 0.01  # the object stays on the table


@pytest.mark.parametrize("variant", ["ignore", "slip"])
def test_phantom_grasp_never_lifts_the_object(clean, variant):
    _, objects, _, infos = _run(_env(PICK), 3, f"phantom_grasp:variant={variant}:magnitude=1.0")
    mode, onset = _labels(infos)
    assert mode == "phantom_grasp" and onset is not None and not infos[-1]["success"]
    table = clean[1][0][2]
    assert clean[1][:, 2].max() > table + 0.02  # the clean run lifts it
    if variant == "ignore":
        assert objects[:, 2].max() < table + 0.02  # the gripper never closes on it
    else:
        assert objects[-1, 2] < table + 0.02  # held with no force (the fingers are heavily damped), it slips out


def test_freeze_drift_and_observation_modes_are_labelled_from_their_onset(clean):
    seen, _, _, infos = _run(_env(PICK), 3, "freeze:onset=20:duration=30")
    hands = np.array([o["state"][:3] for o in seen])
    assert _labels(infos) == ("freeze", 20) and np.abs(np.diff(hands[25:50], axis=0)).max() < 2e-3
    seen, _, _, infos = _run(_env(PICK), 3, "drift:onset=15:magnitude=0.3")
    assert _labels(infos) == ("drift", 15) and all(np.array_equal(a["state"], b["state"])
                                                    for a, b in zip(seen[:16], clean[0][:16]))
    seen, _, _, infos = _run(_env(PICK), 3, "obs_noise:onset=5")
    assert _labels(infos) == ("obs_noise", 5) and not np.array_equal(seen[5]["state"], clean[0][5]["state"])


# -- determinism, randomisation, crash isolation -------------------------------------------------
def test_same_seed_injection_and_randomisation_give_an_identical_trajectory():
    env = _env(PICK)

    def trajectory(seed: int) -> np.ndarray:
        seen, _, actions, _ = _run(env, seed, "drift:onset=30:magnitude=0.05",
                                   {"friction": (0.5, 1.5), "object_mass": (0.5, 2.0), "object_shift": 0.02})
        return np.concatenate([np.array([np.concatenate([o["state"], o["env_state"]]) for o in seen[:-1]]),
                               actions], axis=1)

    first = trajectory(4)
    trajectory(5)  # another episode in between must not leak into the next one
    assert np.array_equal(first, trajectory(4))
    assert not np.array_equal(first[0], trajectory(5)[0])


def test_randomisation_is_applied_per_episode_and_undone_after():
    env = _env(PICK)
    model = env.sim.env.model
    plain, _ = env.reset(seed=2)
    body = env.sim._main_body
    nominal = float(model.body_mass[body])
    obs, _ = env.reset(seed=2, options={"randomize": {"object_mass": (2.0, 2.0), "object_shift": 0.05}})
    assert model.body_mass[body] == pytest.approx(2 * nominal)
    assert 0 < np.abs(obs["env_state"][:2] - plain["env_state"][:2]).max() <= 0.05 + 1e-6
    env.reset(seed=2)
    assert model.body_mass[body] == pytest.approx(nominal)


def test_an_unstable_simulation_errors_only_its_episode(monkeypatch):
    """MuJoCo's bad-acceleration warning (it then resets the state by itself) errors that episode only."""
    import mujoco
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    from plugins.envs.metaworld_sim import MetaWorldSimulation

    episodes, real_reset, real_step = [0], MetaWorldSimulation.reset, SawyerXYZEnv.step

    def counting_reset(self, seed, randomization):
        episodes[0] += 1
        real_reset(self, seed, randomization)

    def unstable(self, action):
        result = real_step(self, action)
        if episodes[0] == 3 and self.curr_path_length == 4:  # the second episode (the first reset is the env's own)
            self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number += 1
        return result

    monkeypatch.setattr(MetaWorldSimulation, "reset", counting_reset)
    monkeypatch.setattr(SawyerXYZEnv, "step", unstable)
    env = harness.make_env(PICK, seed=0)
    try:
        results = [run_episode(EpisodeSpec(PICK, seed), env=env) for seed in (0, 1, 2)]
    finally:
        env.close()
    assert [r.errored for r in results] == [False, True, False]
    assert "MuJoCo became unstable at step 4" in results[1].error and results[0].success and results[2].success
