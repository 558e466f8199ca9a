"""The fusion choices of the GRU pipeline: late (the paper's), a joint GRU, both, or the held-out choice."""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest

from harness.data import RolloutSet
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.gru import SignalGRU, StackedGRUStepper, stratified_split
from harness.detect.persistence import load_detector, save_detector
from harness.detect.pipeline import JOINT
from harness.eval import auc_max_pooled, per_step_log_loss
from plugins.detectors.info import TriInfoDetector

SMALL = dict(length=(40, 60), failure_rate=0.5, state_emb_dim=16, action_emb_dim=8)
SIGNALS = ("h_a", "i_a_a1", "i_ss1_a")


@pytest.fixture(scope="module")
def train():
    return make_synthetic_rollouts(40, seed=0, id_prefix="train", **SMALL)


@pytest.fixture(scope="module")
def test_set():
    return make_synthetic_rollouts(12, seed=2, id_prefix="test", **SMALL)


def small(**params):
    return TriInfoDetector(projection="pca", hidden_size=16, epochs=3, **params)


@pytest.mark.parametrize("fusion, members, fused", [
    ("late", SIGNALS, SIGNALS),
    ("joint", (JOINT,), (JOINT,)),
    ("late+joint", (*SIGNALS, JOINT), (*SIGNALS, JOINT)),
])
def test_each_fusion_fits_and_fuses_its_members(fusion, members, fused, train, test_set, tmp_path):
    detector = small(fusion=fusion).fit(train, seed=0)
    assert tuple(detector.grus_) == members and detector.fused_ == fused
    probabilities = detector.probabilities(test_set)
    assert all(p.shape == (r.length, len(members)) for p, r in zip(probabilities, test_set))
    mean, std = detector.fusion_.statistics(fused)
    columns = [members.index(m) for m in fused]
    for scores, p in zip(detector.score(test_set), probabilities):
        np.testing.assert_allclose(scores, (p[:, columns].mean(axis=1) - mean) / std)
    if JOINT in members:  # the joint GRU reads all three signals, with fan-in input weights
        joint = detector.grus_[JOINT]
        assert joint.input_dim_ == 3 and joint.input_init == "fan_in"
        assert all(detector.grus_[s].input_init == "torch" for s in SIGNALS if s in members)
    rollout = test_set[1]
    monitor = detector.monitor()
    streamed = [monitor.step(rollout.state_emb[t], rollout.action_emb[t]).score for t in range(rollout.length)]
    np.testing.assert_allclose(streamed, detector.score(RolloutSet([rollout]))[0], rtol=0, atol=1e-5,
                               equal_nan=True)
    loaded = load_detector(save_detector(detector, tmp_path / fusion))
    assert loaded.fused_ == fused
    for a, b in zip(loaded.score(test_set), detector.score(test_set)):
        np.testing.assert_array_equal(a, b)


def test_the_joint_member_can_be_fused_alone_or_left_out_after_fitting(train, test_set):
    both = small(fusion="late+joint").fit(train, seed=0)
    late = small(fusion="late").fit(train, seed=0)
    for a, b in zip(both.with_fusion(SIGNALS).score(test_set), late.score(test_set)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)  # same seeds: the same per-signal GRUs
    assert [len(s) for s in both.with_fusion((JOINT,)).score(test_set)] == list(test_set.lengths())
    with pytest.raises(ValueError, match="cannot fuse"):
        late.with_fusion((JOINT,))


def test_per_step_log_loss_pools_scored_steps():
    p = [np.array([np.nan, 0.5, 0.9]), np.array([0.2])]
    expected = -np.mean([np.log(0.5), np.log(0.9), np.log(0.8)])
    assert per_step_log_loss(p, np.array([1, 0])) == pytest.approx(expected, rel=1e-12)
    assert np.isfinite(per_step_log_loss([np.array([1.0, 0.0])], np.array([0])))  # clipped, not infinite


def test_select_chooses_on_held_out_rollouts_and_refits_its_choice_on_all(train, test_set):
    detector = small(fusion="select", selection_fraction=0.3).fit(train, seed=4)
    assert set(detector.selection_) == {"late", "late+joint", "joint"}
    best = max(("late", "late+joint", "joint"), key=lambda c: detector.selection_[c])
    assert detector.fused_ == detector.members_of(best)
    # the held-out AUCs are those of every member fitted on the kept rollouts only
    kept, held = stratified_split(train.labels(), 0.3, 4)
    assert len(held) == 12
    normalised = detector.normalised_signals(train)
    subset = copy.copy(detector)  # the same signals and scaler
    subset.fusion = "late+joint"
    subset.fit_grus([normalised[i] for i in kept], train.labels()[kept], seed=4)
    held_probabilities = subset._probabilities([normalised[i] for i in held])
    for candidate, auc in detector.selection_.items():
        assert auc == auc_max_pooled(subset._mean_of(held_probabilities, subset.members_of(candidate)),
                                     train.labels()[held])
    # the kept members are the choice fitted on every training rollout
    fixed = small(fusion=best).fit(train, seed=4)
    for a, b in zip(detector.score(test_set), fixed.score(test_set)):
        np.testing.assert_array_equal(a, b)
    assert re.fullmatch(re.escape(" + ".join(detector.fused_)) + r" \(held-out AUC late [01]\.\d{3}, "
                        r"late\+joint [01]\.\d{3}, joint [01]\.\d{3}\)", detector.fit_notes()["fusion"])
    assert "fusion" not in small(fusion="late").fit(train, seed=0).fit_notes()


def test_a_stepper_gru_reads_its_columns_and_a_nan_column_is_fed_as_zero():
    rng = np.random.default_rng(0)
    sequences = [rng.normal(size=(int(rng.integers(8, 14)), 3)) for _ in range(10)]
    for s in sequences:
        s[:3] = np.nan
        s[5, 1] = np.nan  # one column unscored: the joint GRU reads the others, the step is NaN
    labels = [0, 1] * 5
    single = SignalGRU(hidden_size=8, epochs=2).fit([s[:, 2] for s in sequences], labels, seed=0)
    joint = SignalGRU(hidden_size=8, epochs=2, input_init="fan_in").fit(sequences, labels, seed=1)
    stepper = StackedGRUStepper([single, joint], [(2,), (0, 1, 2)])
    streamed = np.array([stepper.step(x) for x in sequences[0]])
    batch = np.column_stack([single.predict_proba([sequences[0][:, 2]])[0], joint.predict_proba(sequences[:1])[0]])
    np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-6, equal_nan=True)
    assert np.isnan(streamed[5, 1]) and np.isfinite(streamed[5, 0]) and np.isfinite(streamed[6]).all()
    with pytest.raises(ValueError, match="as many input columns as its input dimension"):
        StackedGRUStepper([single, joint], [(2,), (0, 1)])
    with pytest.raises(ValueError, match="input columns up to 2; got 2 inputs"):
        stepper.step(np.zeros(2))
