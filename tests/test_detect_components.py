"""SignalGRU, mean fusion, the mode diagnoser and the logistic-regression subset search."""

from __future__ import annotations

import numpy as np
import pytest

from harness.detect.diagnosis import ModeDiagnoser
from harness.detect.fusion import MeanFusion
from harness.detect.gru import SignalGRU, StackedGRUStepper
from plugins.detectors.step_logreg import feature_results_table, subset_search
from harness.errors import NotFittedError


def _sequences(n=40, seed=0):
    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 2
    sequences = [rng.normal(size=int(rng.integers(20, 40))) + label * np.linspace(0, 3, 1) for label in labels]
    sequences = [s + (label * np.linspace(0, 2, len(s))) for s, label in zip(sequences, labels)]
    return sequences, labels


def test_gru_learns_reduces_loss_and_is_deterministic():
    sequences, labels = _sequences()
    gru = SignalGRU(hidden_size=16, epochs=25, batch_size=8).fit(sequences, labels, seed=3)
    assert gru.history_["loss"][-1] < gru.history_["loss"][0] - 0.05
    probabilities = gru.predict_proba(sequences)
    assert [len(p) for p in probabilities] == [len(s) for s in sequences]
    assert np.mean([p[-1] for p, y in zip(probabilities, labels) if y]) > np.mean(
        [p[-1] for p, y in zip(probabilities, labels) if not y]) + 0.3
    twin = SignalGRU(hidden_size=16, epochs=25, batch_size=8).fit(sequences, labels, seed=3)
    for a, b in zip(probabilities, twin.predict_proba(sequences)):
        np.testing.assert_array_equal(a, b)


def test_independent_fits_in_threads_give_the_sequential_models_and_restore_torch_threads():
    import torch

    from harness.detect.gru import fit_independent

    sequences, labels = _sequences(12)
    inputs = [sequences, [s[::-1].copy() for s in sequences], [2 * s for s in sequences]]
    previous = torch.get_num_threads()
    models = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            grus = fit_independent([SignalGRU(hidden_size=8, epochs=3) for _ in inputs], inputs, labels, [4, 5, 6])
            models[threads] = [gru.model_.state_dict() for gru in grus]
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(previous)
    for sequential, threaded in zip(models[1], models[2]):
        assert all(torch.equal(sequential[name], threaded[name]) for name in sequential)
    alone = SignalGRU(hidden_size=8, epochs=3).fit(inputs[1], labels, seed=5).model_.state_dict()
    assert all(torch.equal(alone[name], models[2][1][name]) for name in alone)


def test_a_cell_on_one_torch_thread_may_fit_its_signals_in_more_threads(monkeypatch):
    """independent_fit_threads (what the runner sets for a cell with cores to itself) overrides torch's one
    thread: the fits run in worker threads, and the models are the sequential ones."""
    import threading

    import torch

    from harness.detect.gru import fit_independent, independent_fit_threads

    sequences, labels = _sequences(12)
    inputs = [sequences, [2 * s for s in sequences]]
    fitted_in: set[str] = set()
    fit = SignalGRU.fit

    def recording_fit(self, *args, **kwargs):
        fitted_in.add(threading.current_thread().name)
        return fit(self, *args, **kwargs)

    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        sequential = fit_independent([SignalGRU(hidden_size=8, epochs=2) for _ in inputs], inputs, labels, [1, 2])
        monkeypatch.setattr(SignalGRU, "fit", recording_fit)
        with independent_fit_threads(2):
            threaded = fit_independent([SignalGRU(hidden_size=8, epochs=2) for _ in inputs], inputs, labels, [1, 2])
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(previous)
    assert threading.main_thread().name not in fitted_in and len(fitted_in) == 2
    for one, other in zip(sequential, threaded):
        assert all(torch.equal(one.model_.state_dict()[k], v) for k, v in other.model_.state_dict().items())
    with pytest.raises(ValueError, match="at least 1"):
        with independent_fit_threads(0):
            pass


def test_gru_architecture_matches_the_paper():
    sequences, labels = _sequences(8)
    module = SignalGRU(hidden_size=32, epochs=1).fit(sequences, labels).model_
    assert module.gru.input_size == 1 and module.gru.hidden_size == 32 and module.gru.num_layers == 1
    head = [type(m).__name__ for m in module.head]
    assert head == ["Linear", "ReLU", "Dropout", "Linear"] and module.head[0].out_features == 16
    assert module.head[2].p == 0.1


def test_early_stopping_keeps_the_best_epoch():
    sequences, labels = _sequences(60)
    gru = SignalGRU(hidden_size=8, epochs=60, batch_size=4, learning_rate=1e-2, validation_fraction=0.3, patience=3).fit(
        sequences, labels)
    assert len(gru.history_["loss"]) < 60 and gru.best_epoch_ == int(np.argmin(gru.history_["val_loss"]))


def test_default_trains_every_epoch_on_every_rollout():
    """Early stopping is off by default: all epochs run, no rollout is held out, the last epoch's weights stay."""
    sequences, labels = _sequences(20)
    gru = SignalGRU(hidden_size=8, epochs=7).fit(sequences, labels)
    assert gru.validation_fraction == 0.0 and len(gru.history_["loss"]) == 7 and gru.history_["val_loss"] == []
    assert gru.best_epoch_ == 6


def test_min_updates_raises_the_updates_of_a_small_training_set_only():
    """``min_updates`` ties training to data size: 20 rollouts in batches of 8 are 3 steps a pass, so 4 epochs
    are 12 steps and 30 steps take 10 passes; a set large enough for ``epochs`` alone keeps its 50 epochs' steps."""
    sequences, labels = _sequences(20)
    gru = SignalGRU(hidden_size=8, epochs=4, batch_size=8, min_updates=30).fit(sequences, labels)
    assert gru.updates_ == 30 and gru.passes_ == 10 and len(gru.history_["loss"]) == 10
    assert SignalGRU(epochs=50, batch_size=16, min_updates=2000).updates_for(180) == 2000
    assert SignalGRU(epochs=50, batch_size=16, min_updates=2000).updates_for(1000) == 50 * 63
    assert SignalGRU(epochs=50, batch_size=16).updates_for(10) == 50


def _long_sequences(n: int, length: int, seed: int = 0) -> tuple[list[np.ndarray], np.ndarray]:
    """Rollouts whose failures drift upwards over ``length`` steps."""
    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 2
    return [rng.normal(size=length) + label * np.linspace(0, 2, length) for label in labels], labels


def test_rollouts_no_longer_than_the_truncation_train_exactly_as_whole_sequences():
    sequences, labels = _sequences(24)  # 20-39 steps
    whole = SignalGRU(hidden_size=8, epochs=5, batch_size=8, truncation=None).fit(sequences, labels, seed=1)
    parts = SignalGRU(hidden_size=8, epochs=5, batch_size=8, truncation=40).fit(sequences, labels, seed=1)
    assert whole.updates_ == parts.updates_ == 15 and whole.passes_ == parts.passes_ == 5
    for a, b in zip(whole.predict_proba(sequences), parts.predict_proba(sequences)):
        np.testing.assert_array_equal(a, b)


def test_truncation_spends_the_paper_s_updates_on_parts_of_long_rollouts():
    """16 rollouts of 120 steps in batches of 8, parts of 40 steps: 6 epochs' 12 updates are 2 passes of 2 batches
    x 3 parts; the model still learns, and differs from the whole-sequence fit."""
    sequences, labels = _long_sequences(16, 120)
    gru = SignalGRU(hidden_size=8, epochs=6, batch_size=8, truncation=40, learning_rate=1e-2).fit(sequences, labels)
    assert gru.updates_ == 12 and gru.passes_ == 2 and len(gru.history_["loss"]) == 2
    late = [p[-1] for p in gru.predict_proba(sequences)]
    assert np.mean([p for p, y in zip(late, labels) if y]) > np.mean([p for p, y in zip(late, labels) if not y])
    whole = SignalGRU(hidden_size=8, epochs=6, batch_size=8, truncation=None, learning_rate=1e-2).fit(
        sequences, labels)
    assert whole.passes_ == 6 and not np.allclose(late, [p[-1] for p in whole.predict_proba(sequences)])


def test_a_part_without_a_scored_step_takes_no_update():
    """The first 50 of 120 steps are unscored (NaN): of the three 40-step parts the first has no scored step."""
    sequences, labels = _long_sequences(8, 120)
    for sequence in sequences:
        sequence[:50] = np.nan
    gru = SignalGRU(hidden_size=8, epochs=4, batch_size=8, truncation=40).fit(sequences, labels)
    assert gru.updates_ == 4 and gru.passes_ == 2


def test_a_sequence_run_in_parts_with_its_carried_state_equals_the_whole_run():
    """The training path (two parts through gru_sequence, the state carried) equals torch's GRU on the whole."""
    import torch

    sequences, labels = _long_sequences(4, 90)
    model = SignalGRU(hidden_size=8, epochs=1, batch_size=4).fit(sequences, labels).model_
    inputs = torch.as_tensor(np.stack(sequences)[:, :, None], dtype=torch.float32)
    with torch.no_grad():
        first, state = model.carry(inputs[:, :40], torch.zeros(4, 8), None)
        second, _ = model.carry(inputs[:, 40:], state, None)
        np.testing.assert_allclose(torch.cat([first, second], dim=1).numpy(), model(inputs).numpy(), atol=1e-6)


def test_truncation_must_be_a_positive_number_of_steps():
    with pytest.raises(ValueError, match="truncation must be"):
        SignalGRU(truncation=0)


def test_memory_horizon_spreads_the_update_gate_s_memory_over_the_horizon_and_leaves_the_other_gates():
    """Chrono initialisation: each unit's update-gate bias is log(u), u in [1, T − 1], i.e. a memory of
    1 + u steps at a zero input; the reset and candidate gates keep torch's initialisation."""
    import torch

    sequences, labels = _sequences(12)
    size, horizon = 64, 150
    chrono = SignalGRU(hidden_size=size, epochs=1, learning_rate=1e-12, memory_horizon=horizon)
    plain = SignalGRU(hidden_size=size, epochs=1, learning_rate=1e-12)
    chrono_gru, plain_gru = (g.fit(sequences, labels, seed=2).model_.gru for g in (chrono, plain))
    bias = (chrono_gru.bias_ih_l0 + chrono_gru.bias_hh_l0).detach()
    memory = 1.0 + torch.exp(bias[size:2 * size])  # 1 / (1 − z) at a zero input and state
    assert memory.min() >= 2.0 - 1e-4 and memory.max() <= horizon + 1e-3
    assert memory.min() < 15 and memory.max() > horizon - 15  # spread over the horizon, not bunched
    for rows in (slice(0, size), slice(2 * size, 3 * size)):
        assert torch.allclose(chrono_gru.bias_ih_l0[rows], plain_gru.bias_ih_l0[rows], atol=1e-9)
    assert torch.allclose(chrono_gru.weight_hh_l0, plain_gru.weight_hh_l0, atol=1e-9)
    again = SignalGRU(hidden_size=size, epochs=1, learning_rate=1e-12, memory_horizon=horizon)
    assert torch.equal(again.fit(sequences, labels, seed=2).model_.gru.bias_ih_l0, chrono_gru.bias_ih_l0)
    with pytest.raises(ValueError, match="memory_horizon must be"):
        SignalGRU(memory_horizon=1)


def test_fan_in_input_init_rescales_torch_s_input_weights_to_the_input_s_fan_in_and_leaves_the_rest():
    """``input_init="fan_in"``: the input-to-gate weights are torch's draws rescaled from U(±1/√hidden) to
    U(±√(3 / input_dim)) (variance 1 / input_dim); recurrent weights and biases stay torch's."""
    import torch

    sequences, labels = _sequences(12)
    size = 64
    grus = {init: SignalGRU(hidden_size=size, epochs=1, learning_rate=1e-12, input_init=init).fit(
        sequences, labels, seed=2).model_.gru for init in ("torch", "fan_in")}
    plain, fan_in = grus["torch"], grus["fan_in"]
    assert torch.allclose(fan_in.weight_ih_l0, plain.weight_ih_l0 * np.sqrt(3.0 * size), atol=1e-6)
    assert float(fan_in.weight_ih_l0.abs().max()) <= np.sqrt(3.0) + 1e-6
    assert float(fan_in.weight_ih_l0.std()) == pytest.approx(1.0, abs=0.1)
    for name in ("weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
        assert torch.allclose(getattr(fan_in, name), getattr(plain, name), atol=1e-9)
    wide = [np.stack([s, -s, 0.5 * s], axis=1) for s in sequences]
    three = SignalGRU(hidden_size=size, epochs=1, learning_rate=1e-12, input_init="fan_in").fit(wide, labels)
    assert float(three.model_.gru.weight_ih_l0.std()) == pytest.approx(1.0 / np.sqrt(3.0), abs=0.06)
    with pytest.raises(ValueError, match="input_init must be one of"):
        SignalGRU(input_init="xavier")


def test_stepper_equals_batch_and_state_round_trips():
    """The stepper's single-precision products keep it within 1e-6 of the float64 batch (observed: ~1e-9)."""
    sequences, labels = _sequences(12)
    grus = [SignalGRU(hidden_size=16, epochs=3).fit(sequences, labels, seed=s) for s in range(2)]
    stepper = StackedGRUStepper(grus)
    streamed = np.array([stepper.step(np.array([x, x])) for x in sequences[0]])
    batch = np.stack([g.predict_proba(sequences[:1])[0] for g in grus], axis=1)
    np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-6)
    assert not np.array_equal(streamed, batch)  # it is the single-precision path, not a float64 copy
    rebuilt = SignalGRU.from_state_dict(grus[0].state_dict())
    np.testing.assert_array_equal(rebuilt.predict_proba(sequences[:2])[1], grus[0].predict_proba(sequences[:2])[1])


def test_a_scaled_step_is_the_scaler_then_the_step_then_the_fused_mean():
    """step_scaled (the monitor's one call) equals MetricScaler's transforms, step() and the mean of the fused
    columns, NaN kept NaN, clipping on or off."""
    from harness.info import MetricScaler

    sequences, labels = _sequences(12)
    grus = [SignalGRU(hidden_size=16, epochs=2).fit(sequences, labels, seed=s) for s in range(3)]
    rng = np.random.default_rng(4)
    raw = rng.normal(scale=4.0, size=(30, 3))
    raw[:4] = np.nan
    raw[10, 1] = np.nan
    columns = np.array([2, 0])
    for clip in (1.5, None):
        scaler = MetricScaler("robust", clip).fit([rng.normal(size=(50, 3))])
        fused, separate = StackedGRUStepper(grus), StackedGRUStepper(grus)
        for values in raw:
            scaled = np.empty(3)
            p_fail = fused.step_scaled(values, scaler.center_, scaler.scale_, np.inf if clip is None else clip,
                                       columns, scaled)
            expected = separate.step(scaler.transform(values))[columns]
            np.testing.assert_array_equal(scaled, scaler.transform(values, clipped=False))
            assert np.array_equal(p_fail, expected.sum() / 2, equal_nan=True)


def test_gru_input_errors():
    with pytest.raises(NotFittedError):
        SignalGRU().predict_proba([np.zeros(3)])
    with pytest.raises(ValueError, match="sequence 1: infinite value at step 2"):
        SignalGRU(epochs=1).fit([np.zeros(4), np.array([0, 0, np.inf])], [0, 1])
    with pytest.raises(ValueError, match="one label per sequence"):
        SignalGRU(epochs=1).fit([np.zeros(4)], [0, 1])
    with pytest.raises(ValueError, match="no sequence has a scored"):
        SignalGRU(epochs=1).fit([np.full(4, np.nan), np.full(3, np.nan)], [0, 1])


def test_gru_nan_steps_are_unscored_and_leave_the_loss_and_the_rest_unchanged():
    """NaN steps are fed as 0, masked from the loss and scored NaN; a NaN prefix equals a zero prefix elsewhere."""
    rng = np.random.default_rng(0)
    sequences = [np.concatenate([np.full(5, np.nan), rng.normal(label, 1.0, 20)]) for label in (0, 1) * 8]
    labels = [0, 1] * 8
    gru = SignalGRU(hidden_size=8, epochs=3, validation_fraction=0.0).fit(sequences, labels, seed=0)
    zeroed = [np.nan_to_num(s) for s in sequences]
    scores = gru.predict_proba(sequences)
    assert all(np.isnan(p[:5]).all() and np.isfinite(p[5:]).all() for p in scores)
    for p, q in zip(scores, gru.predict_proba(zeroed)):
        np.testing.assert_allclose(p[5:], q[5:], rtol=0, atol=1e-12)
    # the loss ignores the masked steps: a fit on the zero-filled inputs sees 5 more steps per rollout
    assert gru.history_["loss"] != SignalGRU(hidden_size=8, epochs=3, validation_fraction=0.0).fit(
        zeroed, labels, seed=0).history_["loss"]
    stepper = StackedGRUStepper([gru])
    streamed = np.array([stepper.step(np.array([x]))[0] for x in sequences[1]])
    np.testing.assert_allclose(streamed, scores[1], rtol=0, atol=1e-6, equal_nan=True)


def test_fusion_subsets_are_exact_without_retraining():
    rng = np.random.default_rng(0)
    train = [rng.uniform(size=(int(rng.integers(10, 20)), 3)) for _ in range(15)]
    fusion = MeanFusion().fit(("a", "b", "c"), train)
    pooled = np.vstack(train)
    for subset, columns in ((("a", "b", "c"), [0, 1, 2]), (("c", "a"), [2, 0]), (("b",), [1])):
        fused = pooled[:, columns].mean(axis=1)
        mean, std = fusion.statistics(subset)
        assert mean == pytest.approx(fused.mean()) and std == pytest.approx(fused.std())
        probability, score = fusion.fuse(pooled, subset)
        np.testing.assert_allclose(probability, fused)
        np.testing.assert_allclose(score.mean(), 0, atol=1e-12)
    with pytest.raises(ValueError, match="cannot fuse"):
        fusion.statistics(("d",))


def test_diagnoser_rules_and_progress_alignment():
    rng = np.random.default_rng(0)
    names = ("h_a", "i_a_a1", "i_ss1_a")
    successes = [np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)]) + rng.normal(scale=0.1, size=(50, 3))
                 for _ in range(20)]
    diagnoser = ModeDiagnoser(threshold=2.0).fit(names, successes)
    z = diagnoser.z_scores(np.array([1.0, 0.0, 0.0]), 1.0)
    assert abs(z[0]) < 1.5  # h_a = 1 is normal at the end, where successes reach 1
    assert diagnoser.z_scores(np.array([1.0, 0.0, 0.0]), 0.0)[0] > 5  # but not at the start
    assert diagnoser.mode_of(np.array([-3.0, -3.0, 0.0])).mode == "freeze"
    assert diagnoser.mode_of(np.array([3.0, -3.0, 0.0])).mode == "drift"
    assert diagnoser.mode_of(np.array([0.0, -1.0, -3.0])).mode == "phantom_grasp"
    assert diagnoser.mode_of(np.array([0.0, 3.0, 0.0])).mode == "unknown"
    assert diagnoser.mode_of(np.array([3.0, -3.0, 0.5])).drivers == ("h_a", "i_a_a1")
    again = ModeDiagnoser.from_state(diagnoser.to_state())
    np.testing.assert_array_equal(again.z_scores(successes[0], np.linspace(0, 1, 50)),
                                  diagnoser.z_scores(successes[0], np.linspace(0, 1, 50)))


def test_subset_search_ranks_all_255_subsets():
    rng = np.random.default_rng(0)
    names = [f"m{i}" for i in range(8)]

    def data(n):
        labels = np.arange(n) % 2
        return [rng.normal(size=(30, 8)) + np.r_[2.0 * y, 1.0 * y, np.zeros(6)] for y in labels], labels

    (train, y_train), (test, y_test) = data(40), data(20)
    results = subset_search(names, train, y_train, test, y_test)
    assert len(results) == 255 and results[0].auc >= results[-1].auc
    assert set(results[0].signals) >= {"m0"}
    assert max((r for r in results if r.size == 1), key=lambda r: r.auc).signals == ("m0",)
    table = feature_results_table(results)
    assert len(table) == 4 * 7 + 1 and table[0][:2] == (1, 1) and table[-1][0] == 8
