"""The Rollout data model validates itself and names the episode and field in every error."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import RolloutValidationError
from tests.helpers import make_rollout


def test_valid_rollout_keeps_float_dtypes_and_promotes_ints():
    rollout = make_rollout(actions=np.arange(30).reshape(10, 3))
    assert rollout.actions.dtype == np.float64
    assert rollout.state_emb.dtype == np.float32
    assert rollout.length == 10 and rollout.label == 0


def test_one_dimensional_step_fields_become_columns():
    rollout = make_rollout(actions=np.linspace(0, 1, 10))
    assert rollout.actions.shape == (10, 1)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_name_episode_field_and_step(bad):
    emb = np.zeros((10, 4))
    emb[7, 2] = bad
    with pytest.raises(RolloutValidationError) as caught:
        make_rollout("ep-nan", action_emb=emb)
    message = str(caught.value)
    assert "ep-nan" in message and "'action_emb'" in message and "step(s) 7" in message
    assert caught.value.field == "action_emb" and caught.value.episode_id == "ep-nan"


def test_length_mismatch_names_the_short_field():
    with pytest.raises(RolloutValidationError, match=r"episode 'ep-1': field 'state_emb': has 9 steps"):
        make_rollout("ep-1", state_emb=np.zeros((9, 5)))


def test_sampled_chunks_need_four_dimensions():
    with pytest.raises(RolloutValidationError, match="sampled_chunks.*4 dimensions"):
        make_rollout(sampled_chunks=np.zeros((10, 3, 2)))


def test_zero_sized_feature_dimension_is_rejected():
    with pytest.raises(RolloutValidationError, match="zero-sized"):
        make_rollout(latent=np.zeros((10, 0)))


def test_failure_onset_must_be_inside_the_episode():
    with pytest.raises(RolloutValidationError, match="failure_onset 10 is outside"):
        make_rollout(success=False, failure_onset=10)


def test_required_field_missing_and_empty_episode():
    with pytest.raises(RolloutValidationError, match="'actions': is required"):
        make_rollout(actions=None)
    with pytest.raises(RolloutValidationError, match="has no steps"):
        make_rollout(length=0)


def test_success_must_be_boolean_and_seed_an_int():
    with pytest.raises(RolloutValidationError, match="success"):
        make_rollout(success="yes")
    with pytest.raises(RolloutValidationError, match="seed"):
        make_rollout(seed=1.5)


def test_replace_revalidates():
    rollout = make_rollout()
    with pytest.raises(RolloutValidationError):
        rollout.replace(actions=np.zeros((3, 3)))
    assert rollout.replace(latent=None).latent is None


def test_info_describes_shapes_without_arrays(rollouts):
    info = rollouts[0].info()
    assert info.shapes["sampled_chunks"] == (4, 5, 4)
    assert info.length == rollouts[0].length
    assert type(info).from_json(info.to_json()) == info
