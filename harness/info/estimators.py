"""k-NN estimators with the max-norm: Kozachenko-Leonenko entropy and KSG mutual information.

These exact formulas are the public API (natural logarithms, nats):

* ``entropy_kl(x, k)``: H = ψ(N) − ψ(k) + d·log 2 + (d/N)·Σ_i log ε_i, where ε_i
  is the max-norm distance from x_i to its k-th nearest neighbour.
* ``mi_ksg(x, y, k)``: KSG algorithm 1, I = ψ(k) + ψ(N) − ⟨ψ(n_x+1) + ψ(n_y+1)⟩,
  where ε_i is the k-th neighbour distance in the joint space (max of the two
  max-norm distances) and n_x, n_y count the points strictly closer than ε_i
  in the x- and y-space.

Tie rule: if some ε_i is zero (repeated samples, as from a frozen robot), the
estimate is recomputed after adding a fixed, deterministic jitter of size
1e-10·max|x| to each variable (:data:`harness.info.kernels.JITTER`). A
constant input therefore has a finite, very low entropy (about
d·log(1e-10·max|x|)) and a mutual information near 0. Inputs without a zero
ε_i are never jittered, so they get the formulas exactly.

Cost is O(N²·d) time and O(N²) memory; these are meant for windows and test
sets of up to a few thousand samples.
"""

from __future__ import annotations

import numpy as np

from harness.info import kernels
from harness.info.metrics import ENTROPY, MUTUAL_INFORMATION

def as_samples(values: np.ndarray, name: str) -> np.ndarray:
    """``values`` as a finite float64 array (N, d); 1-D input is one column. Errors name the first bad row."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise ValueError(f"{name} must have shape (N,) or (N, d), got {array.shape}")
    if array.shape[1] == 0:
        raise ValueError(f"{name} is zero-dimensional (shape {array.shape}); it needs at least one feature")
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{name} has a non-finite value (NaN or Inf) in row {row}")
    return np.ascontiguousarray(array)


def check_k(k: int, n_samples: int) -> int:
    """``k`` as an int, which must leave at least one sample beyond the k neighbours."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k must be a positive integer, got {k!r}")
    if n_samples < k + 1:
        raise ValueError(f"k={k} needs at least {k + 1} samples, got {n_samples}")
    return int(k)


def entropy_kl(x: np.ndarray, k: int = 5) -> float:
    """Kozachenko-Leonenko differential entropy of the samples ``x`` (N,) or (N, d), in nats."""
    x = as_samples(x, "x")
    k = check_k(k, len(x))
    return _estimate([x], ENTROPY, k)


def mi_ksg(x: np.ndarray, y: np.ndarray, k: int = 5) -> float:
    """KSG (algorithm 1) mutual information between paired samples ``x`` and ``y``, in nats."""
    x, y = as_samples(x, "x"), as_samples(y, "y")
    if len(x) != len(y):
        raise ValueError(f"x and y must have the same number of samples, got {len(x)} and {len(y)}")
    k = check_k(k, len(x))
    return _estimate([x, y], MUTUAL_INFORMATION, k)


def _estimate(variables: list[np.ndarray], kind: int, k: int) -> float:
    n, dim = variables[0].shape
    psi = kernels.digamma_table(n + 1)
    dist = _distances(variables)
    value, tied = kernels.estimate(dist[0], dist[-1], kind, n, k, dim, psi)
    if tied:
        noisy = [kernels.jittered(v, kernels.jitter_table(n, v.shape[1], i)) for i, v in enumerate(variables)]
        dist = _distances(noisy)
        value, tied = kernels.estimate(dist[0], dist[-1], kind, n, k, dim, psi)
    return float(value)


def _distances(variables: list[np.ndarray]) -> np.ndarray:
    n = len(variables[0])
    dist = np.empty((len(variables), n, n))
    for index, values in enumerate(variables):
        kernels.max_norm_distances(values, dist[index])
    return dist
