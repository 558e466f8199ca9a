"""Small torch MLPs and float64 NumPy copies of small torch networks, for inference that is identical in batch and one row at a time.

Online monitors evaluate one step at a time, offline scoring evaluates whole
rollouts; both go through these layers so the numbers agree to rounding
(about 1e-15), which keeps k-NN neighbour orders and alarm decisions the same.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.special import expit

Layer = Callable[[np.ndarray], np.ndarray]


def _linear(weight: np.ndarray, bias: np.ndarray) -> Layer:
    weight_t = np.ascontiguousarray(weight.T)
    return lambda x: x @ weight_t + bias


def _layer_norm(weight: np.ndarray, bias: np.ndarray, eps: float) -> Layer:
    def apply(x: np.ndarray) -> np.ndarray:
        centred = x - x.mean(axis=-1, keepdims=True)
        return centred / np.sqrt((centred ** 2).mean(axis=-1, keepdims=True) + eps) * weight + bias

    return apply


def torch_mlp(sizes: list[int], activation: str = "relu") -> Any:
    """A torch ``Sequential`` of Linear layers of ``sizes`` with ``"relu"`` or ``"silu"`` between them."""
    from torch import nn

    make_activation = {"relu": nn.ReLU, "silu": nn.SiLU}[activation]
    layers: list[Any] = []
    for fan_in, fan_out in itertools.pairwise(sizes):
        layers += [nn.Linear(fan_in, fan_out), make_activation()]
    return nn.Sequential(*layers[:-1])


def numpy_layers(module: Any) -> list[Layer]:
    """The layers of a torch ``Linear``/``Sequential`` of Linear, LayerNorm, (Leaky)ReLU, SiLU, Dropout, Sigmoid."""
    from torch import nn

    modules = list(module) if isinstance(module, nn.Sequential) else [module]
    layers: list[Layer] = []
    for layer in modules:
        params = {name: p.detach().double().numpy().copy() for name, p in layer.named_parameters()}
        if isinstance(layer, nn.Linear):
            layers.append(_linear(params["weight"], params["bias"]))
        elif isinstance(layer, nn.LayerNorm):
            layers.append(_layer_norm(params["weight"], params["bias"], layer.eps))
        elif isinstance(layer, nn.LeakyReLU):
            slope = layer.negative_slope
            layers.append(lambda x, slope=slope: np.where(x >= 0, x, slope * x))
        elif isinstance(layer, nn.ReLU):
            layers.append(lambda x: np.maximum(x, 0.0))
        elif isinstance(layer, nn.SiLU):
            layers.append(lambda x: x * expit(x))
        elif isinstance(layer, nn.Sigmoid):
            layers.append(expit)
        elif not isinstance(layer, nn.Dropout):  # dropout is the identity at inference
            raise TypeError(f"no NumPy counterpart for {type(layer).__name__}")
    return layers


def run(layers: list[Layer], x: np.ndarray) -> np.ndarray:
    for layer in layers:
        x = layer(x)
    return x
