"""Kernels that the compiler can vectorise: a float32 matrix-vector product, and exp, sigmoid and tanh in
float64 (the online monitor) and float32 (GRU training, :mod:`harness.detect.gru_sequence`).

Numba calls the C library's scalar ``exp`` and ``tanh`` (about 7 and 16 ns a
value on this project's machine), which made the transcendentals of an
online GRU step (2,304 of them at hidden 256 for three signals) cost as much
as its matrix products. These loops use only arithmetic, so LLVM runs them
four values per AVX2 instruction.

``exp`` is Cody and Waite's method: x = k·ln 2 + r with |r| ≤ ln 2 / 2, e^r
by its Taylor polynomial to degree 13 (truncation below 1e-17 relative), and
2^k written straight into a float's exponent bits. Its relative error
against NumPy's ``exp`` is a few units in the last place
(``tests/test_simd.py``). Inputs are clamped to [−708, 709], where float64
neither overflows nor leaves the normal range, which changes no sigmoid or
tanh at float64 precision.

The float32 ``*_single`` kernels run the same method at float32's precision
(eight values per instruction): a degree-7 Taylor polynomial (truncation
below 1e-8 relative), ln 2 split as in Cephes, inputs clamped to [−87, 88].
Their relative error against float64 is a few float32 units in the last
place.
"""

from __future__ import annotations

import numba
import numpy as np

_LN2_HI = 0.693147180369123816490  # ln 2 split so that k * _LN2_HI is exact for |k| < 2**11
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700
_SHIFTER = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer held in the low mantissa bits
_LOW, _HIGH = -708.0, 709.0
_JIT = {"nogil": True, "cache": True, "error_model": "numpy"}
_SINGLE = np.float32
_SINGLE_LN2_HI = _SINGLE(0.693359375)  # 9 significant bits: k * _SINGLE_LN2_HI is exact for |k| < 2**15
_SINGLE_LN2_LO = _SINGLE(-2.12194440e-4)
_SINGLE_INV_LN2 = _SINGLE(1.44269504088896338700)
_SINGLE_SHIFTER = _SINGLE(12582912.0)  # 1.5 * 2**23
_SINGLE_LOW, _SINGLE_HIGH = _SINGLE(-87.0), _SINGLE(88.0)
_SINGLE_ONE = _SINGLE(1.0)
_SINGLE_TAYLOR = tuple(_SINGLE(1.0 / factorial) for factorial in (5040.0, 720.0, 120.0, 24.0, 6.0, 2.0, 1.0, 1.0))
_SINGLE_BIAS = np.int32(127)


@numba.njit(**_JIT)
def exp(x: np.ndarray, out: np.ndarray, work: np.ndarray, factor: float = 1.0) -> None:
    """``out[i] = e^(factor · x[i])`` for float64 arrays; ``work`` is scratch of the same size.

    The three arrays must be distinct: the compiler vectorises only loops whose arrays it can prove apart.
    """
    for i in range(x.shape[0]):
        value = min(max(factor * x[i], _LOW), _HIGH)
        shifted = value * _INV_LN2 + _SHIFTER
        k = shifted - _SHIFTER
        r = (value - k * _LN2_HI) - k * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        out[i] = p * r + 1.0
        work[i] = shifted
    bits = work.view(np.int64)
    for i in range(x.shape[0]):
        bits[i] = (bits[i] + 1023) << 52  # the low bits of ``shifted`` hold k; this is 2**k
    scale = work.view(np.float64)
    for i in range(x.shape[0]):
        out[i] *= scale[i]


@numba.njit(**_JIT)
def _sigmoid_of_exp(out: np.ndarray, one: float) -> None:
    """``out = 1 / (1 + out)`` in place, where ``out`` holds e^-x (``one`` in ``out``'s precision)."""
    for i in range(out.shape[0]):
        out[i] = one / (one + out[i])


@numba.njit(**_JIT)
def _tanh_of_exp(out: np.ndarray, one: float) -> None:
    """``out = 1 − 2 / (out + 1)`` in place, where ``out`` holds e^2x (``one`` in ``out``'s precision)."""
    for i in range(out.shape[0]):
        out[i] = one - (one + one) / (out[i] + one)


@numba.njit(**_JIT)
def sigmoid(x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out = 1 / (1 + e^-x)`` elementwise (three distinct arrays, as for :func:`exp`)."""
    exp(x, out, work, -1.0)
    _sigmoid_of_exp(out, 1.0)


@numba.njit(**_JIT)
def tanh(x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out = tanh x = 1 − 2 / (e^2x + 1)`` elementwise, absolute error about 1e-16 (distinct arrays)."""
    exp(x, out, work, 2.0)
    _tanh_of_exp(out, 1.0)


@numba.njit(**_JIT)
def exp_single(x: np.ndarray, out: np.ndarray, work: np.ndarray, factor: float = 1.0) -> None:
    """``out[i] = e^(factor · x[i])`` for float32 arrays (``work``: float32 scratch; three distinct arrays)."""
    scale = _SINGLE(factor)
    c7, c6, c5, c4, c3, c2, c1, c0 = _SINGLE_TAYLOR
    for i in range(x.shape[0]):
        value = min(max(scale * x[i], _SINGLE_LOW), _SINGLE_HIGH)
        shifted = value * _SINGLE_INV_LN2 + _SINGLE_SHIFTER
        k = shifted - _SINGLE_SHIFTER
        r = (value - k * _SINGLE_LN2_HI) - k * _SINGLE_LN2_LO
        out[i] = ((((((c7 * r + c6) * r + c5) * r + c4) * r + c3) * r + c2) * r + c1) * r + c0
        work[i] = shifted
    bits = work.view(np.int32)
    for i in range(x.shape[0]):
        bits[i] = (bits[i] + _SINGLE_BIAS) << 23  # the low bits of ``shifted`` hold k; this is 2**k
    powers = work.view(np.float32)
    for i in range(x.shape[0]):
        out[i] *= powers[i]


@numba.njit(**_JIT)
def sigmoid_single(x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out = 1 / (1 + e^-x)`` for float32 arrays (three distinct arrays)."""
    exp_single(x, out, work, -1.0)
    _sigmoid_of_exp(out, _SINGLE_ONE)


@numba.njit(**_JIT)
def tanh_single(x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """``out = 1 − 2 / (e^2x + 1)`` for float32 arrays, absolute error about 1e-7 (three distinct arrays)."""
    exp_single(x, out, work, 2.0)
    _tanh_of_exp(out, _SINGLE_ONE)


@numba.njit(nogil=True, cache=True, fastmath={"reassoc", "contract"})
def matvec(weights: np.ndarray, vector: np.ndarray, out: np.ndarray) -> None:
    """``out = weights @ vector`` for float32 arrays, eight rows at a time: one pass over ``vector`` serves
    eight rows, which keeps the loads to about one per multiply-add, and each row's sum is reassociated into
    vector lanes (so it differs from a sequential sum in the last bits, the same way on every call)."""
    rows, columns = weights.shape
    blocked = rows - rows % 8
    for row in range(0, blocked, 8):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = np.float32(0.0)
        for j in range(columns):
            x = vector[j]
            s0 += weights[row, j] * x
            s1 += weights[row + 1, j] * x
            s2 += weights[row + 2, j] * x
            s3 += weights[row + 3, j] * x
            s4 += weights[row + 4, j] * x
            s5 += weights[row + 5, j] * x
            s6 += weights[row + 6, j] * x
            s7 += weights[row + 7, j] * x
        out[row] = s0
        out[row + 1] = s1
        out[row + 2] = s2
        out[row + 3] = s3
        out[row + 4] = s4
        out[row + 5] = s5
        out[row + 6] = s6
        out[row + 7] = s7
    for row in range(blocked, rows):
        total = np.float32(0.0)
        for j in range(columns):
            total += weights[row, j] * vector[j]
        out[row] = total
