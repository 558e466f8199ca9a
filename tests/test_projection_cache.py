"""The run-wide cache of fitted projections: a hit is the projection a fresh fit makes, bit for bit, and the key
tells apart every input that changes a fit."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data.synthetic import make_synthetic_rollouts
from harness.detect.signals import InfoSignals
from harness.info.projection import make_projection
from harness.info.projection_cache import fit_key, fit_projection, projection_cache


@pytest.fixture(scope="module")
def rollouts():
    return make_synthetic_rollouts(12, seed=0, length=(20, 30), state_emb_dim=24, action_emb_dim=16)


def _vae():
    return make_projection("vae", latent_dim=3, epochs=2)


@pytest.mark.parametrize("kind", ["vae", "pca"])
def test_a_cached_projection_projects_exactly_as_a_fresh_fit(tmp_path, rollouts, kind):
    def fresh():
        return make_projection(kind, latent_dim=3, **({"epochs": 2} if kind == "vae" else {}))

    expected = fresh().fit(rollouts, seed=3)
    with projection_cache(tmp_path) as cache:
        first = fit_projection(fresh(), rollouts, seed=3)
        second = fit_projection(fresh(), rollouts, seed=3)
    assert (cache.hits, cache.misses) == (1, 1) and len(list(tmp_path.glob("*.pt"))) == 1
    assert second is not first  # loaded from the folder, not the same object
    for rollout in rollouts:
        for fitted in (first, second):
            for got, want in zip(fitted.transform(rollout), expected.transform(rollout)):
                np.testing.assert_array_equal(got, want)


def test_the_key_changes_with_the_seed_the_parameters_and_the_data(rollouts):
    base = fit_key(_vae(), rollouts, 0)
    assert fit_key(_vae(), rollouts, 0) == base
    assert fit_key(_vae(), rollouts, 1) != base
    assert fit_key(make_projection("vae", latent_dim=4, epochs=2), rollouts, 0) != base
    assert fit_key(_vae(), rollouts.filter(lambda info: info.episode_id != rollouts.infos[0].episode_id), 0) != base
    first = rollouts[0]
    nudged = first.state_emb.copy()
    nudged[0, 0] += 1e-3
    changed = type(rollouts)([first.replace(state_emb=nudged), *list(rollouts)[1:]])
    assert fit_key(_vae(), changed, 0) != base


def test_without_a_cache_block_nothing_is_stored_and_a_detectors_signals_share_one_fit(tmp_path, rollouts):
    """Outside a block a fit is a plain fit; inside, two extractors of one configuration (a detector and its
    summary floor) fit the source's projection once and compute the same signals."""
    plain = InfoSignals(window=5, k=2, projection="vae", latent_dim=3, vae_epochs=2).fit(rollouts, seed=0)
    with projection_cache(tmp_path) as cache:
        first = InfoSignals(window=5, k=2, projection="vae", latent_dim=3, vae_epochs=2).fit(rollouts, seed=0)
        second = InfoSignals(window=5, k=2, projection="vae", latent_dim=3, vae_epochs=2).fit(rollouts, seed=0)
    sources = len({info.source for info in rollouts.infos})
    assert (cache.hits, cache.misses) == (sources, sources)
    for a, b, c in zip(plain.compute(rollouts), first.compute(rollouts), second.compute(rollouts)):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
