"""Signal-fusion detectors whose signals are fixed functions of a rollout (nothing to fit before the GRUs).

The action-continuity scores and the chunk scores (GRU-STAC, FIPER-ACE) feed
the same GRU pipeline as Tri-Info; only their signals differ. Their signals
read no policy-specific model, so one fitted detector scores any policy.
Chunk signals need each source's call period (``exec_horizon``), which the
detector remembers from its training rollouts (``sources_``: source
fingerprint → policy name and call period) for its streaming monitor.
"""

from __future__ import annotations

import abc
from typing import Any

from harness.data import RolloutSet
from harness.detect.pipeline import SignalFusionDetector, resolve_source


def training_sources(train: RolloutSet) -> dict[str, tuple[str, int | None]]:
    """Each training source's fingerprint → (policy name, exec_horizon)."""
    return {info.source: (info.policy, info.exec_horizon) for info in train.infos}


class FixedSignalDetector(SignalFusionDetector):
    """Base of GRU-pipeline detectors whose signals need no fitting. Subclasses compute signals and streams."""

    def _set_params(self, params: dict[str, Any]) -> None:
        """Store ``__init__``'s keyword arguments (``locals()``) under their own names."""
        for name in self._param_names():
            value = params[name]
            setattr(self, name, tuple(value) if isinstance(value, list) else value)

    def _fit_signals(self, train: RolloutSet, seed: int) -> None:
        self.sources_ = training_sources(train)

    def monitored_exec_horizon(self, source: str | None) -> int | None:
        """The call period of the trained source a monitor for ``source`` serves."""
        return self.sources_[resolve_source(source, {s: name for s, (name, _) in self.sources_.items()})][1]

    def _signal_state(self) -> dict[str, Any]:
        return {"sources": {source: list(value) for source, value in self.sources_.items()}}

    def _load_signal_state(self, state: dict[str, Any]) -> None:
        self.sources_ = {source: tuple(value) for source, value in state["sources"].items()}

    @abc.abstractmethod
    def _signal_stream(self, source: str | None) -> Any:
        """A stream with ``reset()`` and ``update(record, extra) -> (m,)`` equal to :meth:`_signals`."""
