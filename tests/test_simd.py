"""harness.simd: the vectorisable exp, sigmoid, tanh and float32 matrix-vector product the online monitor runs on."""

from __future__ import annotations

import numpy as np
import pytest

from harness import simd


def _inputs() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.concatenate([np.linspace(-800.0, 800.0, 40_001), rng.normal(scale=6.0, size=20_000),
                           [0.0, -0.0, 1e-300, -1e-300, 1e-9, -1e-9, 708.0, -708.0, 709.0]])


def test_exp_is_within_two_ulps_of_numpy_and_clamps_where_float64_would_overflow():
    x = _inputs()
    out, work = np.empty_like(x), np.empty_like(x)
    simd.exp(x, out, work)
    expected = np.exp(np.clip(x, -708.0, 709.0))
    assert np.max(np.abs(out - expected) / np.spacing(expected)) <= 2
    assert np.isfinite(out).all() and out.min() > 0
    simd.exp(x, out, work, -1.0)
    expected = np.exp(np.clip(-x, -708.0, 709.0))
    assert np.max(np.abs(out - expected) / np.spacing(expected)) <= 2




@pytest.mark.parametrize("rows", [1, 7, 8, 13, 768])
def test_matvec_is_the_float32_product_for_any_row_count(rows):
    rng = np.random.default_rng(rows)
    weights = rng.normal(size=(rows, 37)).astype(np.float32)
    vector = rng.normal(size=37).astype(np.float32)
    out = np.empty(rows, dtype=np.float32)
    simd.matvec(weights, vector, out)
    exact = weights.astype(np.float64) @ vector.astype(np.float64)
    bound = 37 * np.finfo(np.float32).eps * (np.abs(weights) @ np.abs(vector))
    assert np.all(np.abs(out - exact) <= bound)
    again = np.empty_like(out)
    simd.matvec(weights, vector, again)
    assert np.array_equal(out, again)


def _single_inputs() -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.concatenate([np.linspace(-100.0, 100.0, 40_001), rng.normal(scale=6.0, size=20_000),
                           [0.0, -0.0, 1e-30, -1e-30, 87.0, -87.0, 88.0, -88.0]]).astype(np.float32)


def test_single_precision_exp_is_within_two_float32_ulps_and_clamps_to_its_range():
    x = _single_inputs()
    out, work = np.empty_like(x), np.empty_like(x)
    simd.exp_single(x, out, work)
    expected = np.exp(np.clip(x.astype(np.float64), -87.0, 88.0))
    assert np.max(np.abs(out - expected) / np.spacing(expected.astype(np.float32))) <= 2
    assert np.isfinite(out).all() and out.min() > 0


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


@pytest.mark.parametrize(("kernel", "reference", "inputs", "tolerance"), [
    (simd.sigmoid, _sigmoid, _inputs, 5e-16),
    (simd.tanh, np.tanh, _inputs, 5e-16),
    (simd.sigmoid_single, _sigmoid, _single_inputs, 3e-7),
    (simd.tanh_single, np.tanh, _single_inputs, 3e-7),
])
def test_sigmoid_and_tanh_match_numpy_to_their_precisions_rounding(kernel, reference, inputs, tolerance):
    x = inputs()
    out, work = np.empty_like(x), np.empty_like(x)
    kernel(x, out, work)
    assert out.dtype == x.dtype
    np.testing.assert_allclose(out, reference(x.astype(np.float64)), rtol=0, atol=tolerance)
