"""Tri-Info signals: k-NN entropy and mutual-information estimators, the eight windowed metrics, projections.

* :func:`entropy_kl`, :func:`mi_ksg`: the estimators (exact formulas in :mod:`harness.info.estimators`).
* :data:`METRICS`, :data:`TRIPLET`: the metric ids (see :mod:`harness.info.metrics`).
* :func:`windowed_metrics` (batch) and :class:`WindowedMetrics` (streaming), equal at every step.
* :func:`rolloutset_metrics`: all rollouts of a set, on all cores, cached by content.
* :func:`make_projection`: ``"vae"``, ``"pca"`` or ``"none"``; :class:`MetricScaler`; :func:`metric_correlation`.

Attributes load lazily: numba kernels on first use of an estimator, torch only when a VAE is used.
"""

import importlib
from typing import Any

_EXPORTS = {
    "entropy_kl": "estimators", "mi_ksg": "estimators",
    "METRICS": "metrics", "SPECS": "metrics", "TRIPLET": "metrics", "MetricSpec": "metrics",
    "MetricScaler": "normalize", "metric_correlation": "normalize",
    "per_policy_normalised_metrics": "normalize",
    "IdentityProjection": "projection", "PCAProjection": "projection", "Projection": "projection",
    "VAEProjection": "projection", "make_projection": "projection",
    "SignalCache": "signals", "rolloutset_metrics": "signals",
    "WindowedMetrics": "windows", "windowed_metrics": "windows",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:  # lazy, so that importing the metric ids does not compile kernels
    if name not in _EXPORTS:
        raise AttributeError(f"module 'harness.info' has no attribute {name!r}")
    return getattr(importlib.import_module(f"harness.info.{_EXPORTS[name]}"), name)
