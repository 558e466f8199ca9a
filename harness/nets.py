"""Small torch MLPs, and inference copies of them that give the same numbers in batch and one row at a time.

Online monitors evaluate one step at a time, offline scoring evaluates whole
rollouts; both go through the same copy so the numbers agree, which keeps
k-NN neighbour orders and alarm decisions the same. Two copies:

* :func:`numpy_layers` / :func:`run`: float64 NumPy layers (batch and row
  agree to about 1e-15);
* :class:`SingleMLP`: one compiled call that runs each row through the
  network with float32 matrix products (the precision the networks train in)
  and float64 elsewhere. Every row takes the same path whatever the batch, so
  batch and row agree exactly; at a 500-wide layer it is several times faster
  than float64 NumPy for one row, which is what an online monitor needs.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from scipy.special import expit

from harness import simd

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


_LINEAR, _LAYER_NORM, _LEAKY_RELU, _RELU, _MIN_MAX, _ROUND = 0, 1, 2, 3, 4, 5


class SingleMLP:
    """Inference of a torch ``Linear``/``Sequential`` (Linear, LayerNorm, LeakyReLU, ReLU, Dropout) in one
    compiled call, with float32 matrix products; ``mlp(rows)`` maps (n, in) to (n, out) float64.

    The network is flattened into an op table (kind, fan-in, fan-out, offsets), float32 weights and float64
    biases and norm parameters, so that a single kernel runs any such stack (see the module notes).
    ``min_max=(low, span)`` scales the inputs to ``(x - low) / span`` first and ``round_outputs`` rounds the
    outputs to float32 precision (as float64) last, both in the same call and with the same float64
    operations as NumPy's, so that a projection's whole step is one call.
    """

    def __init__(self, *modules: Any, min_max: tuple[np.ndarray, np.ndarray] | None = None,
                 round_outputs: bool = False) -> None:
        from torch import nn

        ops: list[list[int]] = []
        scalars: list[float] = []
        weights: list[np.ndarray] = []
        params: list[np.ndarray] = []
        offsets = [0, 0]
        width = None

        def add(kind: int, fan_in: int, fan_out: int, weight: np.ndarray | None, *values: np.ndarray,
                scalar: float = 0.0) -> None:
            ops.append([kind, fan_in, fan_out, offsets[0], offsets[1]])
            scalars.append(scalar)
            if weight is not None:
                weights.append(weight.astype(np.float32).ravel())
                offsets[0] += weight.size
            for value in values:
                params.append(value.astype(np.float64).ravel())
                offsets[1] += value.size

        layers = [layer for module in modules
                  for layer in (list(module) if isinstance(module, nn.Sequential) else [module])]
        if min_max is not None:
            low, span = (np.asarray(value, dtype=np.float64).ravel() for value in min_max)
            add(_MIN_MAX, low.size, low.size, None, low, span)
            width = low.size
        for layer in layers:
            tensors = {name: p.detach().double().numpy() for name, p in layer.named_parameters()}
            if isinstance(layer, nn.Linear):
                width = width or layer.in_features
                if layer.in_features != width:
                    raise ValueError(f"Linear expects {layer.in_features} inputs after a layer of {width}")
                add(_LINEAR, layer.in_features, layer.out_features, tensors["weight"], tensors["bias"])
                width = layer.out_features
            elif isinstance(layer, nn.LayerNorm) and width is not None:
                add(_LAYER_NORM, width, width, None, tensors["weight"], tensors["bias"], scalar=layer.eps)
            elif isinstance(layer, nn.LeakyReLU) and width is not None:
                add(_LEAKY_RELU, width, width, None, scalar=layer.negative_slope)
            elif isinstance(layer, nn.ReLU) and width is not None:
                add(_RELU, width, width, None)
            elif not isinstance(layer, nn.Dropout):  # dropout is the identity at inference
                raise TypeError(f"SingleMLP has no counterpart for {type(layer).__name__} (or it comes before the "
                                "first Linear)")
        if width is None or not any(op[0] == _LINEAR for op in ops):
            raise ValueError("SingleMLP needs at least one Linear layer")
        if round_outputs:
            add(_ROUND, width, width, None)
        self.in_features = ops[0][1]
        self.out_features = width
        self._ops = np.array(ops, dtype=np.int64)
        self._scalars = np.array(scalars)
        self._weights = np.concatenate(weights)
        self._params = np.concatenate(params) if params else np.zeros(0)
        self._width = int(self._ops[:, 1:3].max())

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != self.in_features:
            raise ValueError(f"expected rows of shape (n, {self.in_features}), got {rows.shape}")
        out = np.empty((rows.shape[0], self.out_features))
        _run_rows(rows, self._ops, self._scalars, self._weights, self._params, self._width, out)
        return out


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _run_rows(rows: np.ndarray, ops: np.ndarray, scalars: np.ndarray, weights: np.ndarray, params: np.ndarray,
              width: int, out: np.ndarray) -> None:
    """Every row through the op table of :class:`SingleMLP`, one row at a time."""
    current = np.empty(width)
    single_in = np.empty(width, dtype=np.float32)
    single_out = np.empty(width, dtype=np.float32)
    for row in range(rows.shape[0]):
        size = rows.shape[1]
        current[:size] = rows[row]
        for op in range(ops.shape[0]):
            kind, fan_in, fan_out, weight_at, param_at = ops[op]
            if kind == _LINEAR:
                for j in range(fan_in):
                    single_in[j] = current[j]
                matrix = weights[weight_at:weight_at + fan_out * fan_in].reshape((fan_out, fan_in))
                simd.matvec(matrix, single_in[:fan_in], single_out[:fan_out])
                for i in range(fan_out):
                    current[i] = single_out[i] + params[param_at + i]
                size = fan_out
            elif kind == _LAYER_NORM:
                mean = 0.0
                for i in range(size):
                    mean += current[i]
                mean /= size
                variance = 0.0
                for i in range(size):
                    variance += (current[i] - mean) ** 2
                scale = 1.0 / np.sqrt(variance / size + scalars[op])
                for i in range(size):
                    current[i] = (current[i] - mean) * scale * params[param_at + i] + params[param_at + size + i]
            elif kind == _LEAKY_RELU:
                for i in range(size):
                    if current[i] < 0.0:
                        current[i] *= scalars[op]
            elif kind == _MIN_MAX:
                for i in range(size):
                    current[i] = (current[i] - params[param_at + i]) / params[param_at + size + i]
            elif kind == _ROUND:
                for i in range(size):
                    current[i] = np.float32(current[i])
            else:
                for i in range(size):
                    current[i] = max(current[i], 0.0)
        out[row] = current[:size]
