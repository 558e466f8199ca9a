"""RolloutSet-level signals (parallel, cached by content), projections, normalisation and correlation."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data.synthetic import make_synthetic_rollouts
from harness.errors import NotFittedError
from harness.info import (
    METRICS,
    TRIPLET,
    MetricScaler,
    SignalCache,
    VAEProjection,
    make_projection,
    metric_correlation,
    rolloutset_metrics,
    windowed_metrics,
)
from harness.info import signals as signals_module


@pytest.fixture(scope="module")
def rollouts():
    return make_synthetic_rollouts(10, seed=5, length=(40, 60))


def test_parallel_equals_serial_equals_direct(rollouts):
    serial = rolloutset_metrics(rollouts, n_jobs=1, cache=SignalCache(None))
    parallel = rolloutset_metrics(rollouts, n_jobs=2, cache=SignalCache(None))
    for a, b, rollout in zip(serial, parallel, rollouts):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, windowed_metrics(rollout.state_emb, rollout.action_emb))


def test_cache_hits_skip_the_kernel_and_keys_follow_parameters(rollouts, tmp_path, monkeypatch):
    cache = SignalCache(tmp_path / "cache")
    first = rolloutset_metrics(rollouts, metrics=TRIPLET, cache=cache)
    calls = []
    real = signals_module.windowed_metrics
    monkeypatch.setattr(signals_module, "windowed_metrics", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    again = rolloutset_metrics(rollouts, metrics=TRIPLET, cache=cache)
    assert calls == [] and all(np.array_equal(a, b, equal_nan=True) for a, b in zip(first, again))
    rolloutset_metrics(rollouts, metrics=TRIPLET, window=20, cache=cache)
    assert len(calls) == len(rollouts)
    assert len(list((tmp_path / "cache").rglob("*.npy"))) == 2 * len(rollouts)
    assert not list((tmp_path / "cache").rglob("*.tmp"))


@pytest.mark.parametrize("kind", ["none", "pca", "vae"])
def test_projections_give_latent_dim_features(rollouts, kind):
    projection = make_projection(kind, latent_dim=5, **({"epochs": 3} if kind == "vae" else {})).fit(rollouts)
    states, actions = projection.transform(rollouts[0])
    expected = (16, 12) if kind == "none" else (5, 5)
    assert (states.shape[1], actions.shape[1]) == expected
    assert states.dtype == actions.dtype == np.float64 and len(states) == rollouts[0].length
    values = rolloutset_metrics(rollouts[:2], projection=projection, cache=SignalCache(None))
    assert np.isnan(values[0][:29]).all() and np.isfinite(values[0][29:]).all()  # scored from the first full window
    grown = rolloutset_metrics(rollouts[:2], projection=projection, cache=SignalCache(None), warmup="grow")
    assert np.isfinite(grown[0][6:]).all() and np.array_equal(grown[0][29:], values[0][29:])


def test_vae_trains_deterministically_and_round_trips(rollouts, tmp_path):
    vae = VAEProjection(latent_dim=7, state_fields=("state_emb", "obs_state"), epochs=15).fit(rollouts, seed=3)
    for losses in vae.losses_.values():
        assert losses[-1] < losses[0]
    twin = VAEProjection(latent_dim=7, state_fields=("state_emb", "obs_state"), epochs=15).fit(rollouts, seed=3)
    np.testing.assert_array_equal(vae.transform(rollouts[1])[0], twin.transform(rollouts[1])[0])
    vae.save(tmp_path / "vae.pt")
    loaded = VAEProjection.load(tmp_path / "vae.pt")
    for before, after in zip(vae.transform(rollouts[2]), loaded.transform(rollouts[2])):
        np.testing.assert_array_equal(before, after)
    assert loaded.get_params() == vae.get_params() and loaded.losses_ == vae.losses_


def test_vae_takes_its_epochs_but_at_most_max_updates_steps(rollouts):
    rows = sum(r.length for r in rollouts)
    assert VAEProjection(epochs=3, batch_size=8).updates_for(rows) == 3 * -(-rows // 8)
    capped = VAEProjection(epochs=3, batch_size=8, max_updates=5)
    assert capped.updates_for(rows) == 5 and VAEProjection(epochs=3, max_updates=None).updates_for(10**6) == 3 * 3907
    assert all(len(losses) == 1 for losses in capped.fit(rollouts).losses_.values())  # 5 steps: part of one pass
    batches = -(-rows // 8)
    fit = VAEProjection(epochs=3, batch_size=8, max_updates=batches + 1).fit(rollouts)
    assert all(len(losses) == 2 for losses in fit.losses_.values())


def test_vae_architecture_follows_the_paper(rollouts):
    vae = VAEProjection(epochs=1).fit(rollouts)
    linear = [m for m in vae.action_model_.encoder if type(m).__name__ == "Linear"]
    assert [(m.in_features, m.out_features) for m in linear] == [(12, 500), (500, 500)]
    assert vae.action_model_.mean.out_features == 7 and vae.state_model_.mean.in_features == 64
    branch = vae.state_model_.branches[0]
    assert (branch[0].in_features, branch[0].out_features, branch[-1].out_features) == (16, 4, 16)


def test_vae_errors(rollouts):
    with pytest.raises(NotFittedError):
        VAEProjection().transform(rollouts[0])
    with pytest.raises(ValueError, match="unknown projection"):
        make_projection("umap")


@pytest.mark.parametrize("scaling", ["robust", "standard"])
def test_scaler_uses_training_statistics_of_scored_steps_and_keeps_warm_up_nan(rollouts, scaling):
    train = rolloutset_metrics(rollouts, cache=SignalCache(None))
    scaler = MetricScaler(scaling, clip=None).fit(train)
    z = np.vstack([scaler.transform(v) for v in train])
    valid = np.vstack(train)
    valid_rows = np.isfinite(valid).all(axis=1)
    if scaling == "standard":
        np.testing.assert_allclose(z[valid_rows].mean(axis=0), 0, atol=1e-9)
        np.testing.assert_allclose(z[valid_rows].std(axis=0), 1, atol=1e-9)
    else:
        low, median, high = np.percentile(z[valid_rows], [25, 50, 75], axis=0)
        np.testing.assert_allclose(median, 0, atol=1e-9)
        np.testing.assert_allclose(high - low, 1, atol=1e-9)
    assert np.isnan(z[~valid_rows]).all()
    with pytest.raises(NotFittedError):
        MetricScaler().transform(train[0])


def test_metric_correlation_is_a_pooled_pearson_matrix(rollouts):
    arrays = rolloutset_metrics(rollouts, cache=SignalCache(None))
    matrix = metric_correlation(arrays)
    assert matrix.shape == (len(METRICS), len(METRICS))
    np.testing.assert_allclose(np.diag(matrix), 1)
    np.testing.assert_allclose(matrix, matrix.T)
    pooled = np.vstack(arrays)
    pooled = pooled[np.isfinite(pooled).all(axis=1)]
    assert abs(matrix[0, 1] - np.corrcoef(pooled[:, 0], pooled[:, 1])[0, 1]) < 1e-12
    np.testing.assert_allclose(metric_correlation(rollouts, cache=SignalCache(None)), matrix)
