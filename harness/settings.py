"""Process-wide defaults: offline Hugging Face access and a project-local cache.

failbench never downloads models or data sets at run time, so ``HF_HUB_OFFLINE``
is forced on unless the user set it, and ``HF_HOME`` defaults to a folder
inside the project (``.cache/huggingface`` next to ``pyproject.toml`` for a
source checkout, ``~/.cache/failbench/huggingface`` otherwise).
"""

from __future__ import annotations

import os
from pathlib import Path

_SOURCE_ROOT = Path(__file__).resolve().parents[1]


def cache_dir() -> Path:
    """The folder failbench keeps caches in (``FAILBENCH_CACHE`` overrides it)."""
    configured = os.environ.get("FAILBENCH_CACHE")
    if configured:
        return Path(configured)
    if (_SOURCE_ROOT / "pyproject.toml").exists():
        return _SOURCE_ROOT / ".cache"
    return Path.home() / ".cache" / "failbench"


def apply_offline_defaults() -> None:
    """Set ``HF_HUB_OFFLINE=1`` and a project-local ``HF_HOME`` unless already set."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("HF_HOME", str(cache_dir() / "huggingface"))
