"""The detection pipeline: per-signal (and joint) GRUs, mean fusion, functional conformal thresholds, diagnosis,
monitors.

Attributes load lazily, so importing this package does not import torch.
"""

import importlib
from typing import Any

_EXPORTS = {
    "SignalGRU": "gru", "StackedGRUStepper": "gru",
    "MeanFusion": "fusion",
    "FunctionalCP": "conformal", "minimum_calibration_size": "conformal",
    "ModeDiagnoser": "diagnosis", "Diagnosis": "diagnosis", "MODES": "diagnosis",
    "SignalFusionDetector": "pipeline", "SignalMonitor": "pipeline", "StepResult": "pipeline",
    "InfoSignals": "signals",
    "save_detector": "persistence", "load_detector": "persistence",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'harness.detect' has no attribute {name!r}")
    return getattr(importlib.import_module(f"harness.detect.{_EXPORTS[name]}"), name)
