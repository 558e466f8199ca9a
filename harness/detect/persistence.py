"""Saving a fitted detector to a directory and loading it back with identical scores.

Layout::

    DIR/failbench_detector.json   {"format": "failbench.detector", "version": 1, "class": ..., "params": ...}
    DIR/state.pt                  learned state: weights, normalisation, fusion, projections, calibration

``state.pt`` is a torch file of plain containers and tensors, loaded with
``weights_only=True``. The directory is written next to its target and
renamed into place, so an interrupted save leaves the previous one intact.
"""

from __future__ import annotations

import importlib
import json
import os
from pathlib import Path
from typing import Any

from harness.atomic import atomic_directory
from harness.contracts import Detector, capabilities_of

FORMAT = "failbench.detector"
VERSION = 1
MANIFEST = "failbench_detector.json"
STATE = "state.pt"


def save_detector(detector: Detector, directory: str | os.PathLike[str]) -> Path:
    """Write a fitted detector that declares ``persistence`` (``get_state``/``set_state``) to ``directory``."""
    import torch

    if not capabilities_of(detector).persistence:
        raise TypeError(f"{type(detector).__name__} does not support saving: it does not declare "
                        f"Capabilities(persistence=True) with get_state()/set_state()")
    detector._check_fitted()
    directory = Path(directory)
    with atomic_directory(directory) as staging:
        manifest = {"format": FORMAT, "version": VERSION,
                    "class": f"{type(detector).__module__}:{type(detector).__qualname__}",
                    "params": _jsonable(detector.get_params())}
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=1))
        torch.save(detector.get_state(), staging / STATE)
    return directory


def load_detector(directory: str | os.PathLike[str]) -> Detector:
    """Inverse of :func:`save_detector`."""
    import torch

    directory = Path(directory)
    manifest_path = directory / MANIFEST
    if not manifest_path.exists():
        raise FileNotFoundError(f"{directory}: not a saved failbench detector (no {MANIFEST})")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("format") != FORMAT or not isinstance(manifest.get("version"), int):
        raise ValueError(f"{manifest_path}: not a failbench detector manifest")
    if manifest["version"] > VERSION:
        raise ValueError(f"{manifest_path}: version {manifest['version']} is newer than this failbench reads "
                         f"({VERSION}); upgrade failbench")
    module_name, _, qualname = manifest["class"].partition(":")
    cls = importlib.import_module(module_name)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    detector = cls(**manifest["params"])
    detector.set_state(torch.load(directory / STATE, weights_only=True))
    return detector


def _jsonable(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value
