"""Signal-fusion detectors whose signals are fixed functions of a rollout (nothing to fit before the GRUs).

The action-continuity scores and the chunk scores (GRU-STAC, FIPER-ACE) feed
the same GRU pipeline as Tri-Info; only their signals differ. Their signals
read no policy-specific model, so one fitted detector scores any policy.
Chunk signals need each policy's call period (``exec_horizon``), which the
detector remembers from its training rollouts for its streaming monitor.
"""

from __future__ import annotations

import abc
from typing import Any

from harness.data import RolloutSet
from harness.detect.pipeline import SignalFusionDetector


class FixedSignalDetector(SignalFusionDetector):
    """Base of GRU-pipeline detectors whose signals need no fitting. Subclasses compute signals and streams."""

    def _set_params(self, params: dict[str, Any]) -> None:
        """Store ``__init__``'s keyword arguments (``locals()``) under their own names."""
        for name in self._param_names():
            value = params[name]
            setattr(self, name, tuple(value) if isinstance(value, list) else value)

    def _fit_signals(self, train: RolloutSet, seed: int) -> None:
        self.exec_horizons_ = {info.policy: info.exec_horizon for info in train.infos}

    def signal_policies(self) -> list[str]:
        return sorted(self.exec_horizons_)

    def _signal_state(self) -> dict[str, Any]:
        return {"exec_horizons": self.exec_horizons_}

    def _load_signal_state(self, state: dict[str, Any]) -> None:
        self.exec_horizons_ = dict(state["exec_horizons"])

    @abc.abstractmethod
    def _signal_stream(self, policy: str) -> Any:
        """A stream with ``reset()`` and ``update(record, extra) -> (m,)`` equal to :meth:`_signals`."""
