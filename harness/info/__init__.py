"""Tri-Info signals: k-NN entropy and mutual-information estimators, the eight windowed metrics, projections.

* :func:`entropy_kl`, :func:`mi_ksg`: the estimators (exact formulas in :mod:`harness.info.estimators`).
* :data:`METRICS`, :data:`TRIPLET`: the metric ids (see :mod:`harness.info.metrics`).
* :func:`windowed_metrics` (batch) and :class:`WindowedMetrics` (streaming), equal at every step.
* :func:`rolloutset_metrics`: all rollouts of a set, on all cores, cached by content.
* :func:`make_projection`: ``"vae"``, ``"pca"`` or ``"none"``; :class:`MetricScaler`; :func:`metric_correlation`.

The compiled kernels (numba) are imported with this package; torch only when a VAE is used.
"""

from harness.info.estimators import entropy_kl, mi_ksg
from harness.info.metrics import METRICS, SPECS, TRIPLET, MetricSpec
from harness.info.normalize import MetricScaler, metric_correlation
from harness.info.projection import IdentityProjection, PCAProjection, Projection, VAEProjection, make_projection
from harness.info.signals import SignalCache, rolloutset_metrics
from harness.info.windows import WindowedMetrics, windowed_metrics

__all__ = [
    "METRICS", "SPECS", "TRIPLET", "IdentityProjection", "MetricScaler", "MetricSpec", "PCAProjection", "Projection",
    "SignalCache", "VAEProjection", "WindowedMetrics", "entropy_kl", "make_projection", "metric_correlation",
    "mi_ksg", "rolloutset_metrics", "windowed_metrics",
]
