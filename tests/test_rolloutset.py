"""RolloutSet: filtering and seeded, stratified, order-independent splits by episode."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import MissingFieldError, RolloutSet, RolloutValidationError
from harness.data.synthetic import make_synthetic_rollouts
from tests.helpers import make_rollout


def test_len_iter_index_and_slice(rollouts):
    assert len(rollouts) == 12
    assert [r.episode_id for r in rollouts] == rollouts.episode_ids
    assert rollouts[3].episode_id == rollouts.episode_ids[3]
    assert rollouts[2:5].episode_ids == rollouts.episode_ids[2:5]


def test_filter_by_scalar_collection_and_predicate(rollouts):
    failures = rollouts.filter(success=False)
    assert len(failures) == 6 and all(not r.success for r in failures)
    assert len(rollouts.filter(failure_mode=["freeze", "drift"])) == 4
    assert len(rollouts.filter(failure_mode="freeze")) == 2
    assert len(rollouts.filter(lambda info: info.length > 30)) == sum(rollouts.lengths() > 30)
    assert rollouts.successes().labels().sum() == 0 and rollouts.failures().labels().min() == 1


def test_filter_rejects_unknown_fields(rollouts):
    with pytest.raises(ValueError, match="unknown field"):
        rollouts.filter(colour="red")


def test_duplicate_episode_id_is_rejected():
    with pytest.raises(RolloutValidationError, match="episode 'a'.*appears twice"):
        RolloutSet([make_rollout("a"), make_rollout("a")])


def test_split_is_disjoint_complete_stratified_and_seeded():
    data = make_synthetic_rollouts(50, seed=0, failure_rate=0.4)
    train, cal, test = data.split((0.6, 0.2, 0.2), seed=7)
    ids = [set(part.episode_ids) for part in (train, cal, test)]
    assert not (ids[0] & ids[1] or ids[0] & ids[2] or ids[1] & ids[2])
    assert set.union(*ids) == set(data.episode_ids)
    assert [len(p) for p in (train, cal, test)] == [30, 10, 10]
    assert [int(p.labels().sum()) for p in (train, cal, test)] == [12, 4, 4]
    again = data.split((0.6, 0.2, 0.2), seed=7)
    assert [p.episode_ids for p in again] == [p.episode_ids for p in (train, cal, test)]
    other = data.split((0.6, 0.2, 0.2), seed=8)
    assert other[0].episode_ids != train.episode_ids


def test_split_does_not_depend_on_storage_order():
    data = make_synthetic_rollouts(20, seed=1)
    reversed_set = RolloutSet(list(data)[::-1])
    assert [p.episode_ids for p in data.split(seed=3)] == [p.episode_ids for p in reversed_set.split(seed=3)]


def test_split_rejects_bad_fractions(rollouts):
    with pytest.raises(ValueError, match="sum to 1"):
        rollouts.split((0.5, 0.2))


def test_require_reports_missing_field_with_consumer_and_episode(rollouts):
    stripped = RolloutSet([r.replace(sampled_chunks=None) if i == 4 else r for i, r in enumerate(rollouts)])
    with pytest.raises(MissingFieldError) as caught:
        stripped.require(["action_emb", "sampled_chunks"], by="stac")
    assert "stac" in str(caught.value) and rollouts.episode_ids[4] in str(caught.value)
    assert caught.value.field == "sampled_chunks"


def test_dimension_mismatch_within_a_set_names_both_episodes():
    mixed = RolloutSet([make_rollout("a"), make_rollout("b", action_emb=np.zeros((10, 7)))])
    with pytest.raises(RolloutValidationError) as caught:
        mixed.require(["action_emb"], by="tri-info")
    message = str(caught.value)
    assert "episode 'b'" in message and "'a'" in message and "(7,)" in message and "(4,)" in message


def test_concat_keeps_order_and_rejects_overlap():
    a = make_synthetic_rollouts(3, seed=0, id_prefix="a")
    b = make_synthetic_rollouts(2, seed=0, id_prefix="b")
    joined = a + b
    assert joined.episode_ids == a.episode_ids + b.episode_ids
    assert np.array_equal(joined[4].actions, b[1].actions)
    with pytest.raises(RolloutValidationError, match="appears twice"):
        a + a
