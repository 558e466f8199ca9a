"""The tri-info detector family on synthetic rollouts with planted, labelled failures."""

from __future__ import annotations

import numpy as np
import pytest

import harness
from harness.data import RolloutSet
from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.conformal import progress_of
from harness.detect.persistence import load_detector, save_detector
from harness.eval import auc_max_pooled
from harness.testing import check_detector
from plugins.detectors.info import TriInfoDetector
from plugins.detectors.logreg import LogRegDetector

PLANTED = dict(length=(60, 90), failure_rate=0.5, state_emb_dim=64, action_emb_dim=32)


@pytest.fixture(scope="module")
def data():
    return (make_synthetic_rollouts(200, seed=0, id_prefix="train", **PLANTED),
            make_synthetic_rollouts(80, seed=1, id_prefix="cal", **PLANTED),
            make_synthetic_rollouts(90, seed=2, id_prefix="test", **PLANTED))


@pytest.fixture(scope="module")
def trained(data):
    train, calibration, _ = data
    return harness.make_detector("tri-info", projection="pca").fit(train, seed=0).calibrate(calibration, alpha=0.1)


def test_tri_info_separates_planted_failures(trained, data):
    test = data[2]
    assert auc_max_pooled(trained.score(test), test.labels()) >= 0.9


def test_tri_info_chooses_its_fusion_on_held_out_rollouts_by_default(trained):
    assert trained.fusion == "select" and set(trained.selection_) == {"late", "late+joint", "joint"}
    assert trained.fused_ == trained.members_of(max(trained.selection_, key=trained.selection_.get))
    assert harness.make_detector("info:h_a").fusion == "late"  # one metric alone: one GRU, as in the paper


def test_tri_info_grus_start_with_memory_by_default_and_others_with_torch_s_initialisation(trained):
    assert {gru.memory_horizon for gru in trained.grus_.values()} == {40}
    assert harness.make_detector("tri-info", memory_horizon=None).memory_horizon is None
    assert harness.make_detector("var").memory_horizon is None and harness.make_detector("oracle").memory_horizon is None


def test_tri_info_keeps_torch_s_input_weights_by_default_and_passes_fan_in_to_its_grus(trained, data):
    assert [trained.grus_[s].input_init for s in trained.signal_names if s in trained.grus_] == [
        "torch"] * len(set(trained.signal_names) & set(trained.grus_))
    fan_in = TriInfoDetector(projection="pca", hidden_size=16, epochs=1, learning_rate=1e-12,
                             input_init="fan_in").fit(data[0], seed=0)
    assert all(gru.input_init == "fan_in" for gru in fan_in.grus_.values())
    torch_bound = 1.0 / np.sqrt(16)  # torch's U(±1/√hidden); fan-in's is √3 for a 1-d signal
    assert min(float(gru.model_.gru.weight_ih_l0.abs().max()) for gru in fan_in.grus_.values()) > 2 * torch_bound
    assert all(harness.make_detector(name).input_init == "torch" for name in ("var", "oracle", "gru-stac"))


def test_diagnosis_names_the_planted_mode(trained, data):
    failures = data[2].failures()
    diagnoses = trained.diagnose(failures)
    accuracy = np.mean([d.mode == r.failure_mode for d, r in zip(diagnoses, failures)])
    assert accuracy >= 0.8
    assert all(d.drivers for d in diagnoses if d.mode != "unknown")


def test_monitor_reproduces_offline_scores_and_alarms(trained, data):
    test = data[2]
    offline = trained.score(test)
    for index in (0, 1, 50, 89):
        rollout = test[index]
        monitor = trained.monitor(horizon=rollout.length)
        results = [monitor.step(rollout.state_emb[t], rollout.action_emb[t]) for t in range(rollout.length)]
        np.testing.assert_allclose([r.score for r in results], offline[index], rtol=1e-6, atol=1e-6, equal_nan=True)
        assert np.isnan([r.score for r in results[:29]]).all() and not any(r.alarm for r in results[:29])
        first = next((t for t, r in enumerate(results) if r.alarm), None)
        assert first == trained.cp_.alarm_step(offline[index])
        assert results[-1].alarmed == (first is not None)
        assert set(results[-1].signals) == {"h_a", "i_a_a1", "i_ss1_a"} and 0 <= results[-1].p_fail <= 1
    monitor.reset()
    first = test[0]
    again = [monitor.step(first.state_emb[t], first.action_emb[t]).score for t in range(30)]
    assert np.isnan(again[0]) and again[29] == pytest.approx(offline[0][29])


def test_save_and_load_give_identical_scores(trained, data, tmp_path):
    test = data[2][:10]
    path = save_detector(trained, tmp_path / "tri-info")
    loaded = load_detector(path)
    for a, b in zip(trained.score(test), loaded.score(test)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(loaded.cp_.threshold_, trained.cp_.threshold_)
    assert [d.mode for d in loaded.diagnose(test)] == [d.mode for d in trained.diagnose(test)]
    assert loaded.get_params() == trained.get_params()
    save_detector(trained, path)  # overwriting an existing save works
    assert sorted(p.name for p in path.iterdir()) == ["failbench_detector.json", "state.pt"]


def test_signals_can_be_dropped_at_fusion_time(trained, data):
    test = data[2][:5]
    pair = trained.with_fusion(("h_a", "i_a_a1"))
    probabilities = trained.probabilities(test)
    mean, std = trained.fusion_.statistics(("h_a", "i_a_a1"))
    for scores, p in zip(pair.score(test), probabilities):
        np.testing.assert_allclose(scores, (p[:, :2].mean(axis=1) - mean) / std)
    assert trained.fuse is None
    with pytest.raises(ValueError, match="cannot fuse"):
        trained.with_fusion(("h_s",))


def test_single_precision_monitor_agrees_with_offline_scores_at_the_benchmarked_size():
    """The monitor's float32 products (GRUs at hidden 256, the VAE of 256-d embeddings) stay within 1e-5 of the
    float64 offline score at every step; every step further than that from the alarm bound alarms online as
    offline (a calibration success that sets the band sits on it, where rounding may tip either way), and the
    monitor's first alarm is the rule's on its own scores."""
    sizes = dict(length=(70, 90), state_emb_dim=256, action_emb_dim=256)
    train = make_synthetic_rollouts(10, seed=7, **sizes)
    calibration = make_synthetic_rollouts(8, seed=8, failure_rate=0.0, id_prefix="cal", **sizes)
    detector = TriInfoDetector(hidden_size=256, epochs=2, vae_epochs=2).fit(train, seed=0).calibrate(
        calibration, alpha=0.5)  # a low band, so that some rollouts alarm
    rollouts = RolloutSet([*train, *calibration])
    offline = detector.score(rollouts)
    worst, alarming = 0.0, 0
    for rollout, expected in zip(rollouts, offline):
        monitor = detector.monitor(horizon=rollout.length)
        results = [monitor.step(rollout.state_emb[t], rollout.action_emb[t]) for t in range(rollout.length)]
        streamed = np.array([r.score for r in results])
        assert np.array_equal(np.isnan(streamed), np.isnan(expected))
        worst = max(worst, float(np.nanmax(np.abs(streamed - expected))))
        progress = progress_of(rollout.length)
        clear = ~(np.abs(expected - detector.cp_.alarm_bound(progress)) <= 1e-5)
        offline_alarms = detector.cp_.exceeds(expected, progress)
        assert np.array_equal(detector.cp_.exceeds(streamed, progress)[clear], offline_alarms[clear])
        alarming += int(offline_alarms.any())
        first = next((t for t, r in enumerate(results) if r.alarm), None)
        assert first == detector.cp_.alarm_step(streamed)
    assert 0 < worst <= 1e-5
    assert alarming > 0


def test_vae_projection_monitor_and_persistence(tmp_path):
    train = make_synthetic_rollouts(24, seed=5, length=(30, 50), id_prefix="small", **{
        k: v for k, v in PLANTED.items() if k != "length"})
    detector = TriInfoDetector(hidden_size=16, epochs=3, vae_epochs=3).fit(train, seed=1)
    rollout = train[3]
    monitor = detector.monitor()
    streamed = [monitor.step(rollout.state_emb[t], rollout.action_emb[t]).score for t in range(rollout.length)]
    np.testing.assert_allclose(streamed, detector.score(RolloutSet([rollout]))[0], rtol=1e-6, atol=1e-6,
                               equal_nan=True)
    loaded = load_detector(save_detector(detector, tmp_path / "vae"))
    np.testing.assert_array_equal(loaded.score(train[:3])[2], detector.score(train[:3])[2])


def test_unseen_source_is_refused_or_fitted_on_request():
    train = make_synthetic_rollouts(16, seed=6, length=(35, 45), policy="act")
    other = make_synthetic_rollouts(6, seed=7, length=(35, 45), policy="diffusion", id_prefix="other")
    detector = TriInfoDetector(projection="pca", hidden_size=8, epochs=2).fit(train)
    with pytest.raises(ValueError, match="no projection was trained for source 'diffusion@.*unseen_source='fit'"):
        detector.score(other)
    transductive = TriInfoDetector(projection="pca", hidden_size=8, epochs=2, unseen_source="fit").fit(train)
    assert [len(s) for s in transductive.score(other)] == list(other.lengths())
    with pytest.raises(ValueError, match="several sources"):
        TriInfoDetector(projection="pca", hidden_size=8, epochs=2).fit(train + other).monitor()


def test_logreg_is_a_weaker_but_working_baseline(data):
    train, _, test = data
    detector = LogRegDetector(projection="pca").fit(train)
    assert 0.6 <= auc_max_pooled(detector.score(test), test.labels())


def test_bad_parameters_fail_at_construction():
    with pytest.raises(ValueError, match="unknown metric"):
        TriInfoDetector(metrics=("h_x",))
    with pytest.raises(ValueError, match="k=40 is too large"):
        TriInfoDetector(k=40)
    with pytest.raises(ValueError, match="unseen_source"):
        TriInfoDetector(unseen_source="guess")
    with pytest.raises(ValueError, match="warmup must be one of"):
        TriInfoDetector(warmup="half")
    with pytest.raises(ValueError, match="scaling must be one of"):
        LogRegDetector(scaling="minmax")
    with pytest.raises(ValueError, match="fusion must be one of"):
        TriInfoDetector(fusion="stacked")
    with pytest.raises(ValueError, match=r"selection_fraction must lie in \(0, 1\)"):
        TriInfoDetector(fusion="select", selection_fraction=0.0)


@pytest.mark.parametrize("detector", [
    TriInfoDetector(hidden_size=16, epochs=3, vae_epochs=3),
    TriInfoDetector(metrics=("i_s_s1",), projection="pca", hidden_size=16, epochs=3),
    LogRegDetector(vae_epochs=3),
    LogRegDetector(vae_epochs=3, summary=True),
    TriInfoDetector(hidden_size=16, epochs=3, vae_epochs=3, warmup="grow", scaling="standard", clip=None),
    TriInfoDetector(projection="pca", hidden_size=16, epochs=3, fusion="select"),
], ids=["tri-info-small", "info-single-pca", "logreg", "tri-info-summary", "tri-info-v1-pipeline",
        "tri-info-select"])
def test_variants_conform(detector):
    passed = check_detector(detector)
    if isinstance(detector, TriInfoDetector):  # the GRU pipeline: signals, streaming, persistence (+ diagnosis)
        diagnoses = detector.metrics != ("i_s_s1",)
        assert detector.capabilities.diagnosis == diagnoses
        assert len(passed) == 9 + 3 + diagnoses and "check_persistence" in passed
    else:  # LogReg declares nothing beyond fit and score
        assert not detector.capabilities.offered() and len(passed) == 9


@pytest.mark.slow
@pytest.mark.parametrize("detector_id", ["tri-info", "tri-info-8", "logreg", "tri-info-summary"] + [f"info:{m}" for m in (
    "h_s", "h_a", "i_s_a", "i_a_s1", "i_as_s1", "i_ss1_a", "i_s_s1", "i_a_a1")])
def test_every_registered_variant_conforms_with_its_defaults(detector_id):
    assert len(check_detector(detector_id)) >= 9


def test_registered_ids():
    ids = harness.registered("detectors")
    assert {"tri-info", "tri-info-8", "logreg", "tri-info-summary", "info:h_a", "info:i_ss1_a"} <= set(ids)
    assert harness.make_detector("tri-info-summary").summary is True
    assert harness.make_detector("tri-info-8").metrics == ("h_s", "h_a", "i_s_a", "i_a_s1", "i_as_s1", "i_ss1_a",
                                                           "i_s_s1", "i_a_a1")
    assert harness.make_detector("info:h_s").metrics == ("h_s",)
