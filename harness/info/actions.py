"""The four action-continuity scores of the paper's appendix "Alternative Action Metrics", over a sliding window.

For the window W_t of the last ``window`` action embeddings a_{t−W+1..t}
(fewer at the start of an episode):

* ``var``: tr Cov(W_t), the sample covariance with denominator n − 1;
* ``knn``: (1 / (n·k)) Σ_i Σ_{j≤k} ‖a_i − a_nn_j(i)‖₂, neighbours within the window, excluding a_i itself;
* ``cos``: 1 − mean over consecutive pairs of a_i·a_{i+1} / (‖a_i‖‖a_{i+1}‖) (a zero vector has similarity 0);
* ``grad``: mean over consecutive pairs of ‖a_{i+1} − a_i‖₁.

A score is NaN ("no opinion yet") until the first full window, t = W − 1
(``warmup="full"``, the default, as for the information metrics). With
``warmup="grow"`` (outside the paper) it is reported from the first step
whose growing window holds enough points: 2 for ``var``, ``cos`` and
``grad``, k + 1 for ``knn``. Each score is one function of the window, so
offline scoring and a streaming monitor compute the very same numbers.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

ACTION_SCORES = ("var", "knn", "cos", "grad")


def window_variance(window: np.ndarray) -> float:
    """Trace of the sample covariance of the rows of ``window`` (n, d)."""
    return float(np.var(window, axis=0, ddof=1).sum())


def window_knn_distance(window: np.ndarray, k: int) -> float:
    """Mean Euclidean distance from each row to its k nearest other rows."""
    norms = np.einsum("ij,ij->i", window, window)
    squared = np.maximum(norms[:, None] + norms[None, :] - 2.0 * (window @ window.T), 0.0)
    np.fill_diagonal(squared, np.inf)
    nearest = np.partition(squared, k - 1, axis=1)[:, :k]
    return float(np.sqrt(nearest).mean())


def window_cosine_dissimilarity(window: np.ndarray) -> float:
    """One minus the mean cosine similarity of consecutive rows."""
    norms = np.linalg.norm(window, axis=1)
    dots = np.sum(window[:-1] * window[1:], axis=1)
    denominators = norms[:-1] * norms[1:]
    similarity = np.divide(dots, denominators, out=np.zeros_like(dots), where=denominators > 0)
    return float(1.0 - similarity.mean())


def window_gradient(window: np.ndarray) -> float:
    """Mean L1 norm of the differences of consecutive rows."""
    return float(np.abs(np.diff(window, axis=0)).sum(axis=1).mean())


def action_score_function(name: str, k: int = 5) -> tuple[Callable[[np.ndarray], float], int]:
    """The window function of score ``name`` and the fewest points it needs."""
    if name == "var":
        return window_variance, 2
    if name == "knn":
        return (lambda window: window_knn_distance(window, k)), k + 1
    if name == "cos":
        return window_cosine_dissimilarity, 2
    if name == "grad":
        return window_gradient, 2
    raise ValueError(f"unknown action score {name!r}; choose from {ACTION_SCORES}")


def first_action_score_step(name: str, window: int, k: int = 5, warmup: str = "full") -> int:
    """The first step score ``name`` reports under ``warmup``."""
    from harness.info.windows import check_warmup

    _, minimum = action_score_function(name, k)
    return window - 1 if check_warmup(warmup) == "full" else minimum - 1


def windowed_action_score(name: str, actions: np.ndarray, window: int = 30, k: int = 5,
                          warmup: str = "full") -> np.ndarray:
    """Score ``name`` at every step of ``actions`` (T, d), NaN during warm-up."""
    if window < 2:
        raise ValueError(f"window must be at least 2, got {window}")
    score, _ = action_score_function(name, k)
    actions = np.asarray(actions, dtype=np.float64)
    out = np.full(len(actions), np.nan)
    for t in range(first_action_score_step(name, window, k, warmup), len(actions)):
        out[t] = score(actions[max(0, t - window + 1):t + 1])
    return out
