"""harness.nets: the NumPy forward pass used at inference matches torch's, without overflow warnings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from torch import nn

from harness import nets


def test_numpy_layers_match_torch_even_where_exp_would_overflow():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 8), nn.SiLU(), nn.LayerNorm(8), nn.Linear(8, 8), nn.LeakyReLU(0.1),
                          nn.Dropout(0.5), nn.Linear(8, 8), nn.ReLU(), nn.Linear(8, 2), nn.Sigmoid()).double().eval()
    x = np.random.default_rng(0).normal(size=(16, 3)) * np.array([1.0, 100.0, 1000.0])
    with torch.no_grad():
        expected = model(torch.from_numpy(x)).numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert np.allclose(nets.run(nets.numpy_layers(model), x), expected, atol=1e-12)


def test_single_mlp_matches_torch_in_float32_and_gives_each_row_the_same_bits_in_any_batch():
    """The compiled copy the VAE projection uses: float32 products, and batch equal to row by row exactly."""
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(40, 50), nn.LayerNorm(50), nn.LeakyReLU(0.2), nn.Dropout(0.3),
                          nn.Linear(50, 21), nn.ReLU(), nn.Linear(21, 7)).eval()
    x = np.random.default_rng(1).uniform(size=(30, 40))
    mlp = nets.SingleMLP(model)
    batch = mlp(x)
    with torch.no_grad():
        expected = model.double()(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(batch, expected, rtol=0, atol=1e-5 * np.abs(expected).max())
    assert not np.allclose(batch, expected, rtol=0, atol=1e-12)  # it is the float32 path
    for row in range(len(x)):
        assert np.array_equal(mlp(x[row:row + 1])[0], batch[row])
    assert np.array_equal(nets.SingleMLP(model[:4], model[4:])(x), batch)  # several modules chain


def test_single_mlp_scales_its_inputs_and_rounds_its_outputs_exactly_as_numpy_does():
    """``min_max`` and ``round_outputs`` put a projection's NumPy pre- and post-processing in the same call
    with the same float64 operations: the results equal scaling before and rounding after, bit for bit."""
    torch.manual_seed(2)
    model = nn.Sequential(nn.Linear(6, 9), nn.LeakyReLU(0.1), nn.Linear(9, 4)).eval()
    rng = np.random.default_rng(3)
    x = rng.normal(size=(25, 6)) * 40.0
    low, span = rng.normal(size=6), rng.uniform(0.5, 3.0, size=6)
    separate = nets.SingleMLP(model)((x - low) / span).astype(np.float32).astype(np.float64)
    fused = nets.SingleMLP(model, min_max=(low, span), round_outputs=True)(x)
    assert np.array_equal(fused, separate)
    assert not np.array_equal(nets.SingleMLP(model, min_max=(low, span))(x), separate)  # rounding does happen
    with pytest.raises(ValueError, match="Linear expects 6 inputs after a layer of 5"):
        nets.SingleMLP(model, min_max=(low[:5], span[:5]))


def test_single_mlp_refuses_what_it_cannot_run():
    with pytest.raises(TypeError, match="SiLU"):
        nets.SingleMLP(nn.Sequential(nn.Linear(3, 4), nn.SiLU()))
    with pytest.raises(ValueError, match="Linear expects 5 inputs after a layer of 4"):
        nets.SingleMLP(nn.Linear(3, 4), nn.Linear(5, 2))
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        nets.SingleMLP(nn.Linear(3, 4))(np.zeros((2, 4)))
