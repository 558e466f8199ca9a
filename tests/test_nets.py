"""harness.nets: the NumPy forward pass used at inference matches torch's, without overflow warnings."""

from __future__ import annotations

import warnings

import numpy as np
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
