"""Compiled k-NN kernels shared by the one-shot estimators, the batch windows and the streaming monitor.

Everything works from max-norm distance matrices. The distance in a joint
space is the maximum of the distances in its parts, so one matrix per
variable (state, action) and per window serves all eight metrics: a space is
a list of ``(variable, shift)`` parts, where shift 1 selects the next-step
sample (row ``i + 1``) of the same window.

Ties: when some point's k-th neighbour distance is exactly zero (a frozen
robot repeats an embedding), the estimate is recomputed on the same samples
plus a deterministic jitter of relative size ``JITTER`` (see
:func:`jitter_table`); tie-free inputs are never jittered, so their results
are the exact formulas.

All kernels are ``nogil`` so that threads run them on several cores.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.special import digamma

from harness.info.metrics import ENTROPY, NO_PART

#: Relative size of the tie-breaking jitter: ``JITTER * max|x|`` (or ``JITTER`` for an all-zero input).
JITTER = 1e-10
LOG2 = math.log(2.0)
_JIT = {"nogil": True, "cache": True}


def digamma_table(n_max: int) -> np.ndarray:
    """``table[n] = ψ(n)`` for n = 1..n_max (``table[0]`` is unused)."""
    table = np.empty(n_max + 1)
    table[0] = -np.inf
    table[1:] = digamma(np.arange(1, n_max + 1, dtype=np.float64))
    return table


def jitter_table(rows: int, dims: int, variable: int) -> np.ndarray:
    """The fixed pattern in [-1, 1] that breaks ties; row i is added to sample i of a window.

    Each ``variable`` (0 = x or state, 1 = y or action) has its own pattern, so
    jittered copies of identical inputs stay independent.
    """
    return np.random.default_rng([20_240_601, variable]).uniform(-1.0, 1.0, size=(rows, dims))


@numba.njit(**_JIT)
def max_norm_distances(x: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out[i, j]`` with the max-norm distance between rows i and j of ``x``."""
    n, d = x.shape
    for i in range(n):
        out[i, i] = 0.0
        for j in range(i + 1, n):
            largest = 0.0
            for c in range(d):
                gap = abs(x[i, c] - x[j, c])
                if gap > largest:
                    largest = gap
            out[i, j] = largest
            out[j, i] = largest


@numba.njit(**_JIT)
def jittered(x: np.ndarray, pattern: np.ndarray) -> np.ndarray:
    """``x`` plus the tie-breaking jitter, scaled to ``max|x|``."""
    scale = 0.0
    n, d = x.shape
    for i in range(n):
        for c in range(d):
            if abs(x[i, c]) > scale:
                scale = abs(x[i, c])
    if scale == 0.0:
        scale = 1.0
    out = np.empty_like(x)
    for i in range(n):
        for c in range(d):
            out[i, c] = x[i, c] + JITTER * scale * pattern[i, c]
    return out


@numba.njit(**_JIT)
def band_distances(x: np.ndarray, width: int) -> np.ndarray:
    """``band[t, o]`` = max-norm distance between rows t and t + o of ``x`` (o < width; inf past the end).

    Every window of at most ``width`` consecutive rows reads its distances
    from this band, so each pair is computed once per rollout.
    """
    steps, d = x.shape
    band = np.full((steps, width), np.inf)
    for t in range(steps):
        band[t, 0] = 0.0
        for offset in range(1, min(width, steps - t)):
            largest = 0.0
            for c in range(d):
                gap = abs(x[t, c] - x[t + offset, c])
                if gap > largest:
                    largest = gap
            band[t, offset] = largest
    return band


@numba.njit(**_JIT)
def _window_spaces(band_s: np.ndarray, band_a: np.ndarray, start: int, n: int, space_parts: np.ndarray) -> np.ndarray:
    """Distance matrices (n_spaces, n, n) of the window of n rows from ``start``; a space is the max of its parts."""
    spaces = np.zeros((space_parts.shape[0], n, n))
    for q in range(space_parts.shape[0]):
        out = spaces[q]
        for p in range(space_parts.shape[1]):
            variable = space_parts[q, p, 0]
            if variable == NO_PART:
                continue
            shift = space_parts[q, p, 1]
            band = band_s if variable == 0 else band_a
            for i in range(n - shift):
                for j in range(i + 1, n - shift):
                    value = band[start + i + shift, j - i]
                    if value > out[i, j]:
                        out[i, j] = value
                        out[j, i] = value
    return spaces


#: Largest k whose neighbour search keeps the k + 1 nearest distances in registers (:func:`_kth_joint_distances`).
REGISTER_K = 7


@numba.njit(**_JIT)
def _kth_joint_distances(dx: np.ndarray, dy: np.ndarray, m: int, k: int) -> np.ndarray:
    """Each of the m points' k-th neighbour distance in the joint space ``max(dx, dy)`` (itself, at 0, counted
    as the 0-th), an exact selection: every order of comparisons gives the same values.

    Up to :data:`REGISTER_K` the k + 1 smallest distances of a point are held in eight scalars, sorted by
    compare-exchange as its row is read (the matrices are symmetric, so a row is a column): no memory
    traffic and one dependency chain per point, twice as fast as the general path, which keeps them in a
    (k + 1, m) array.
    """
    radius = np.empty(m)
    if k <= REGISTER_K:
        for i in range(m):
            b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = np.inf
            for j in range(m):
                value = max(dx[i, j], dy[i, j])
                b0, value = min(b0, value), max(b0, value)
                b1, value = min(b1, value), max(b1, value)
                b2, value = min(b2, value), max(b2, value)
                b3, value = min(b3, value), max(b3, value)
                b4, value = min(b4, value), max(b4, value)
                b5, value = min(b5, value), max(b5, value)
                b6, value = min(b6, value), max(b6, value)
                b7 = min(b7, value)
            radius[i] = (b0, b1, b2, b3, b4, b5, b6, b7)[k]
        return radius
    best = np.full((k + 1, m), np.inf)
    value = np.empty(m)
    for j in range(m):
        for i in range(m):
            value[i] = max(dx[j, i], dy[j, i])
        for p in range(k + 1):
            for i in range(m):
                smaller = min(best[p, i], value[i])
                value[i] = max(best[p, i], value[i])
                best[p, i] = smaller
    radius[:] = best[k]
    return radius


@numba.njit(**_JIT)
def estimate(dx: np.ndarray, dy: np.ndarray, kind: int, m: int, k: int, entropy_dim: int,
             psi: np.ndarray) -> tuple[float, bool]:
    """Kozachenko-Leonenko entropy of x, or KSG (algorithm 1) mutual information of x and y, over m samples.

    ``dx`` and ``dy`` are the (symmetric) max-norm distance matrices of the
    two spaces; for an entropy pass ``dx`` twice. Returns ``(value, tied)``;
    ``tied`` means some k-th neighbour distance was zero and the value is
    meaningless (the caller retries with jitter).
    """
    radius = _kth_joint_distances(dx, dy, m, k)
    for i in range(m):
        if radius[i] == 0.0:
            return 0.0, True
    total = 0.0
    if kind == ENTROPY:
        for i in range(m):
            total += math.log(radius[i])
        return psi[m] - psi[k] + entropy_dim * LOG2 + entropy_dim * total / m, False
    n_x = np.full(m, -1)  # each point itself is at distance 0 < radius
    n_y = np.full(m, -1)
    for j in range(m):
        for i in range(m):
            n_x[i] += dx[j, i] < radius[i]
            n_y[i] += dy[j, i] < radius[i]
    for i in range(m):
        total += psi[n_x[i] + 1] + psi[n_y[i] + 1]
    return psi[k] + psi[m] - total / m, False


@numba.njit(**_JIT)
def _estimate_all(spaces: np.ndarray, n: int, k: int, kinds: np.ndarray, x_space: np.ndarray, y_space: np.ndarray,
                  next_step: np.ndarray, entropy_dims: np.ndarray, psi: np.ndarray, only: np.ndarray,
                  out: np.ndarray, tied: np.ndarray) -> None:
    for q in range(kinds.shape[0]):
        if only[q]:
            out[q], tied[q] = estimate(spaces[x_space[q]], spaces[y_space[q]], kinds[q], n - next_step[q], k,
                                       entropy_dims[q], psi)


@numba.njit(**_JIT)
def window_metrics(band_s: np.ndarray, band_a: np.ndarray, start: int, n: int, states: np.ndarray,
                   actions: np.ndarray, k: int, kinds: np.ndarray, space_parts: np.ndarray, x_space: np.ndarray,
                   y_space: np.ndarray, next_step: np.ndarray, entropy_dims: np.ndarray, psi: np.ndarray,
                   pattern_s: np.ndarray, pattern_a: np.ndarray, out: np.ndarray) -> None:
    """All requested metrics of the window of n pairs from ``start``, written to ``out``.

    Metric ``q`` uses ``n - next_step[q]`` samples. Metrics with a tie are
    recomputed on the jittered window (``states``, ``actions`` hold its rows).
    """
    metrics = kinds.shape[0]
    tied = np.zeros(metrics, dtype=np.bool_)
    _estimate_all(_window_spaces(band_s, band_a, start, n, space_parts), n, k, kinds, x_space, y_space, next_step,
                  entropy_dims, psi, np.ones(metrics, dtype=np.bool_), out, tied)
    if tied.any():
        window_states = jittered(states[start:start + n], pattern_s)
        window_actions = jittered(actions[start:start + n], pattern_a)
        spaces = _window_spaces(band_distances(window_states, n), band_distances(window_actions, n), 0, n,
                                space_parts)
        _estimate_all(spaces, n, k, kinds, x_space, y_space, next_step, entropy_dims, psi, tied.copy(), out, tied)


@numba.njit(**_JIT)
def rollout_metrics(states: np.ndarray, actions: np.ndarray, window: int, k: int, kinds: np.ndarray,
                    space_parts: np.ndarray, x_space: np.ndarray, y_space: np.ndarray, next_step: np.ndarray,
                    entropy_dims: np.ndarray, psi: np.ndarray, pattern_s: np.ndarray, pattern_a: np.ndarray,
                    out: np.ndarray) -> None:
    """Metrics at every step of one rollout: a growing window until ``window`` samples, then sliding.

    Steps with fewer than ``k + 2`` samples get NaN (the warm-up).
    """
    band_s = band_distances(states, window)
    band_a = band_distances(actions, window)
    for t in range(states.shape[0]):
        start = max(0, t - window + 1)
        n = t - start + 1
        if n < k + 2:
            out[t, :] = np.nan
            continue
        window_metrics(band_s, band_a, start, n, states, actions, k, kinds, space_parts, x_space, y_space,
                       next_step, entropy_dims, psi, pattern_s, pattern_a, out[t])


@numba.njit(**_JIT)
def _push(rows: np.ndarray, band: np.ndarray, count: int, row: np.ndarray) -> int:
    """Append ``row`` to the window buffer ``rows`` (``count`` rows pushed so far) and update its distance band.

    ``band`` is the buffer's :func:`band_distances` (``band[t, o]`` the distance of rows t and t + o), kept
    across pushes: a full window shifts up by one row, and only the new row's distances are computed.
    Returns the number of rows now in the window.
    """
    window = rows.shape[0]
    if count < window:
        position = count
    else:
        position = window - 1
        for t in range(window - 1):
            rows[t] = rows[t + 1]
            for offset in range(window - 1 - t):
                band[t, offset] = band[t + 1, offset]
    rows[position] = row
    band[position, 0] = 0.0
    for t in range(position):
        largest = 0.0
        for c in range(rows.shape[1]):
            gap = abs(rows[t, c] - row[c])
            if gap > largest:
                largest = gap
        band[t, position - t] = largest
    return position + 1


@numba.njit(**_JIT)
def stream_step(states: np.ndarray, actions: np.ndarray, band_s: np.ndarray, band_a: np.ndarray, count: int,
                state: np.ndarray, action: np.ndarray, k: int, kinds: np.ndarray, space_parts: np.ndarray,
                x_space: np.ndarray, y_space: np.ndarray, next_step: np.ndarray, entropy_dims: np.ndarray,
                psi: np.ndarray, pattern_s: np.ndarray, pattern_a: np.ndarray, out: np.ndarray) -> bool:
    """Push one pair into the window buffers and their distance bands (``count`` pairs seen so far) and fill
    ``out`` for that step.

    Returns False, touching nothing, if the pair has a non-finite value.
    """
    for value in state:
        if not math.isfinite(value):
            return False
    for value in action:
        if not math.isfinite(value):
            return False
    _push(states, band_s, count, state)
    n = _push(actions, band_a, count, action)
    if n < k + 2:
        out[:] = np.nan
    else:
        window_metrics(band_s, band_a, 0, n, states, actions, k, kinds, space_parts, x_space, y_space, next_step,
                       entropy_dims, psi, pattern_s, pattern_a, out)
    return True
