"""Domain randomisation: options reach the simulators' physics, draws are seeded, mistakes are named."""

from __future__ import annotations

import numpy as np
import pytest

import harness
from plugins.envs.randomization import Randomization

OPTIONS = {"friction": (0.2, 0.4), "object_mass": (2.0, 3.0), "damping": (1.0, 2.0), "object_shift": 0.05}


@pytest.fixture(scope="module")
def pybullet_env():
    env = harness.make_env("pybullet:push_cube", seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def maniskill_env():
    env = harness.make_env("maniskill:PushCube-v1", seed=0)
    yield env
    env.close()


def test_draws_are_seeded_and_independent_of_other_options():
    full, friction_only = Randomization(**OPTIONS), Randomization(friction=(0.2, 0.4))
    a, b = (r.sample(np.random.default_rng(7)) for r in (full, full))
    assert a.friction_scale == b.friction_scale and np.array_equal(a.layout_shift, b.layout_shift)
    assert friction_only.sample(np.random.default_rng(7)).friction_scale == a.friction_scale
    assert 0.2 <= a.friction_scale <= 0.4 and 2.0 <= a.mass_scale <= 3.0 and np.abs(a.layout_shift).max() <= 0.05


def test_pybullet_physics_follow_the_draws(pybullet_env):
    c, cube = pybullet_env.sim.client, pybullet_env.sim.objects["cube"]
    pybullet_env.reset(seed=3, options={"randomize": OPTIONS})
    mass, friction = c.getDynamicsInfo(cube, -1)[:2]  # PyBullet does not report linear damping back
    assert 2.0 * 0.064 <= mass <= 3.0 * 0.064 and 0.1 <= friction <= 0.2
    pybullet_env.reset(seed=3)
    assert c.getDynamicsInfo(cube, -1)[0] == pytest.approx(0.064)


@pytest.mark.parametrize("which", ["pybullet_env", "maniskill_env"])
def test_object_shift_moves_the_whole_layout(which, request):
    env = request.getfixturevalue(which)
    nominal = env.split_observation(env.reset(seed=3)[0])
    shifted = env.split_observation(env.reset(seed=3, options={"randomize": {"object_shift": 0.05}})[0])
    delta = shifted["cube_pos"] - nominal["cube_pos"]
    assert 0 < np.abs(delta[:2]).max() <= 0.05 and abs(delta[2]) < 1e-3
    assert np.allclose(shifted["goal_pos"] - nominal["goal_pos"], delta, atol=1e-4)


def test_maniskill_physics_follow_the_draws(maniskill_env):
    body = maniskill_env.sim.env.obj._bodies[0]
    nominal_mass = body.mass
    maniskill_env.reset(seed=3, options={"randomize": OPTIONS})
    material = body.collision_shapes[0].physical_material
    assert 2.0 * nominal_mass <= body.mass <= 3.0 * nominal_mass and 1.0 <= body.linear_damping <= 2.0
    assert material.static_friction < 0.3
    maniskill_env.reset(seed=3)
    assert body.mass == pytest.approx(nominal_mass)


def test_bad_ranges_are_named():
    with pytest.raises(ValueError, match="randomize option 'object_mass' must be a range"):
        Randomization(object_mass=(2.0, 1.0))
    with pytest.raises(ValueError, match="'camera_shift' is a half-width"):
        Randomization(camera_shift=-1)


@pytest.mark.slow
def test_maniskill_camera_images_and_camera_shift():
    env = harness.make_env("maniskill:PickCube-v1", seed=0, obs_mode="rgb")
    try:
        nominal = env.reset(seed=1)[0]["rgb"]
        shifted = env.reset(seed=1, options={"randomize": {"camera_shift": 0.05}})[0]["rgb"]
        again = env.reset(seed=1)[0]["rgb"]
    finally:
        env.close()
    assert nominal.shape == (128, 128, 3) and nominal.dtype == np.uint8
    assert np.array_equal(nominal, again) and np.abs(shifted.astype(int) - nominal).mean() > 1
