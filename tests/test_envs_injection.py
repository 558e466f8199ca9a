"""Failure injection: each mode changes the trajectory as intended, from its onset, and records its label."""

from __future__ import annotations

import numpy as np
import pytest

import harness
from plugins.envs.injection import Injection, parse_injections

T = 30


@pytest.fixture(scope="module")
def env():
    env = harness.make_env("pybullet:pick_cube", seed=0)
    yield env
    env.close()


def _run(env, inject=None, seed: int = 2, steps: int = T):
    """Observations (with true TCP and cube positions), actions and the last info of an expert episode."""
    expert = env.make_expert()
    obs, info = env.reset(seed=seed, options={"inject": inject})
    expert.reset(seed)
    seen, true, infos = [obs], [env.sim.robot_state()["qpos"].copy()], [info]
    cube = [env.sim.task_state()["cube_pos"].copy()]
    for _ in range(steps):
        obs, _, _, _, info = env.step(expert.act(obs))
        seen.append(obs)
        true.append(env.sim.robot_state()["qpos"].copy())
        cube.append(env.sim.task_state()["cube_pos"].copy())
        infos.append(info)
    return seen, np.array(true), np.array(cube), infos


@pytest.fixture(scope="module")
def clean(env):
    return _run(env)


def _grasp_step(clean) -> int:
    _, qpos, _, _ = clean
    return int(np.argmax(qpos[:, 7] + qpos[:, 8] < 0.045))


def _first_divergence(a: np.ndarray, b: np.ndarray) -> int:
    return int(np.argmax(np.any(np.abs(a - b) > 1e-9, axis=1)))


def test_no_injection_is_labelled_none(clean):
    assert clean[3][-1]["failure_mode"] == "none" and clean[3][-1]["failure_onset"] is None


def test_freeze_holds_the_arm_still_for_its_span(env, clean):
    _, qpos, _, infos = _run(env, "freeze:onset=4:duration=6")
    assert infos[-1]["failure_mode"] == "freeze" and infos[-1]["failure_onset"] == 4
    assert _first_divergence(qpos, clean[1]) == 5
    assert np.abs(np.diff(qpos[7:11, :7], axis=0)).max() < np.abs(np.diff(clean[1][7:11, :7], axis=0)).max()
    assert infos[3]["failure_mode"] == "none"


def test_drift_grows_an_offset_from_its_onset(env, clean):
    _, qpos, _, infos = _run(env, "drift:onset=3:magnitude=0.3")
    assert infos[-1]["failure_mode"] == "drift" and infos[-1]["failure_onset"] == 3
    assert _first_divergence(qpos, clean[1]) == 4
    assert np.abs(qpos - clean[1])[T].max() > np.abs(qpos - clean[1])[6].max()


def test_phantom_grasp_ignores_the_gripper_command(env, clean):
    _, qpos, cube, infos = _run(env, "phantom_grasp")
    assert infos[-1]["failure_mode"] == "phantom_grasp"
    assert infos[-1]["failure_onset"] == _grasp_step(clean) - 1
    assert (qpos[:, 7] > 0.035).all() and not infos[-1]["success"]
    assert cube[-1][2] < 0.03  # the cube never left the table


def test_phantom_grasp_slip_cuts_the_grip_force_once_held(env, clean):
    _, qpos, cube, infos = _run(env, "phantom_grasp:variant=slip:magnitude=1.0")
    assert infos[-1]["failure_mode"] == "phantom_grasp"
    assert infos[-1]["failure_onset"] >= _grasp_step(clean) - 1
    assert cube[-1][2] < clean[2][-1][2] - 0.02


def test_drop_opens_the_gripper_while_carrying(env, clean):
    grasped = _grasp_step(clean) + 3
    _, qpos, cube, infos = _run(env, f"drop:onset={grasped}")
    onset = infos[-1]["failure_onset"]
    assert infos[-1]["failure_mode"] == "drop" and onset >= grasped
    assert qpos[onset + 3, 7] > qpos[onset, 7] + 0.005
    assert cube[-1][2] < 0.03 and not infos[-1]["success"]


def test_drop_waits_for_a_grasp(env):
    _, _, _, infos = _run(env, "drop:onset=0", steps=3)
    assert infos[-1]["failure_mode"] == "none"


def test_knock_displaces_the_object_once(env, clean):
    _, _, cube, infos = _run(env, "knock:onset=2:magnitude=0.06")
    assert infos[-1]["failure_mode"] == "knock" and infos[-1]["failure_onset"] == 2
    assert np.array_equal(cube[:3], clean[2][:3])
    assert np.linalg.norm(cube[3, :2] - clean[2][3, :2]) == pytest.approx(0.06, abs=0.01)


def test_obs_noise_corrupts_only_what_the_policy_sees(env, clean):
    seen, qpos, _, infos = _run(env, "obs_noise:onset=5:magnitude=0.05:duration=1")
    assert infos[-1]["failure_mode"] == "obs_noise" and infos[-1]["failure_onset"] == 5
    assert np.array_equal(seen[4]["state"], clean[0][4]["state"])
    assert np.abs(seen[5]["env_state"] - clean[0][5]["env_state"]).max() > 0.01
    assert np.array_equal(qpos[:6], clean[1][:6])


def test_obs_delay_shows_old_observations(env):
    seen, _, _, infos = _run(env, "obs_delay:onset=6:magnitude=3")
    assert infos[-1]["failure_mode"] == "obs_delay" and infos[-1]["failure_onset"] == 6
    assert np.array_equal(seen[6]["state"], seen[3]["state"]) and np.array_equal(seen[7]["state"], seen[4]["state"])


def test_visual_shift_changes_images_and_needs_rendering():
    env = harness.make_env("pybullet:pick_cube", seed=0, obs_mode="rgb")
    try:
        seen, _, _, infos = _run(env, "visual_shift:onset=2", steps=4)
        reference, _, _, _ = _run(env, None, steps=4)
    finally:
        env.close()
    assert seen[0]["rgb"].shape == (128, 128, 3) and seen[0]["rgb"].dtype == np.uint8
    assert np.array_equal(seen[1]["rgb"], reference[1]["rgb"])
    assert np.abs(seen[2]["rgb"].astype(int) - reference[2]["rgb"]).mean() > 5
    assert infos[-1]["failure_mode"] == "visual_shift" and infos[-1]["failure_onset"] == 2
    with pytest.raises(ValueError, match="visual_shift alters camera images; make the env with obs_mode='rgb'"):
        harness.make_env("pybullet:pick_cube", seed=0, inject="visual_shift")


def test_injections_combine_and_label_in_order_of_onset(env):
    _, _, _, infos = _run(env, "obs_noise:onset=8,knock:onset=3")
    assert infos[-1]["failure_mode"] == "knock+obs_noise" and infos[-1]["failure_onset"] == 3
    assert [i["mode"] for i in infos[-1]["injections"]] == ["knock", "obs_noise"]


def test_drawn_onsets_are_seeded(env):
    onsets = [_run(env, "freeze", seed=seed, steps=1)[3][-1]["injections"][0]["onset"] for seed in (1, 1, 2, 3, 4)]
    assert onsets[0] == onsets[1] and len(set(onsets[1:])) > 1


def test_injection_specs_parse_and_reject_mistakes():
    assert parse_injections("none") == () and parse_injections(None) == ()
    assert parse_injections("freeze:onset=3:duration=4:variant=hold,drift") == (
        Injection("freeze", onset=3, duration=4, variant="hold"), Injection("drift"))
    assert parse_injections([{"mode": "knock", "magnitude": 0.1}]) == (Injection("knock", magnitude=0.1),)
    with pytest.raises(ValueError, match="unknown failure mode 'explode'; modes are knock, freeze"):
        parse_injections("explode")
    with pytest.raises(ValueError, match="bad injection setting 'speed=3'"):
        parse_injections("drift:speed=3")
    with pytest.raises(ValueError, match="freeze: unknown variant 'melt'"):
        parse_injections("freeze:variant=melt")
    with pytest.raises(ValueError, match="each failure mode may be injected once"):
        harness.make_env("pybullet:pick_cube", seed=0, inject="knock,knock")
