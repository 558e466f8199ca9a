"""Native alarm rules of baselines, reported beside the harness's functional CP (which every detector gets).

:class:`QuantileRule` is Sentinel's ``ep_iid_cum`` rule, also FAIL-Detect's
``CPband=False`` path: a constant threshold at ``np.quantile(…, 1 − α)``
(linear interpolation, not a finite-sample conformal index) of the
calibration successes' per-episode maximum score; a rollout alarms at the
first step whose score reaches it (``>=``, as in Sentinel).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Self

import numpy as np

from harness.errors import NotFittedError


class QuantileRule:
    """Constant threshold from successes' maximum scores. Learned: ``threshold_``."""

    def __init__(self, alpha: float = 0.05) -> None:
        if not 0 < alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        self.alpha = alpha

    def fit(self, success_scores: Sequence[np.ndarray]) -> Self:
        if len(success_scores) == 0:
            raise ValueError("the native quantile rule needs at least one successful calibration rollout")
        maxima = [float(np.max(curve)) for curve in success_scores]
        self.threshold_ = float(np.quantile(maxima, 1 - self.alpha))
        return self

    def alarm_step(self, scores: np.ndarray) -> int | None:
        """The first step whose score reaches the threshold, or None."""
        if not hasattr(self, "threshold_"):
            raise NotFittedError("QuantileRule is not fitted yet")
        above = np.flatnonzero(np.asarray(scores) >= self.threshold_)
        return int(above[0]) if len(above) else None
