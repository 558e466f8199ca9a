"""Windowed metrics for every rollout of a RolloutSet: projected, computed on all cores, cached by content.

The cache key is a hash of the exact kernel inputs (the projected state and
action arrays) and the parameters, so a changed projection, window, k or
metric list can never return stale numbers. Entries are ``.npy`` files
written atomically under ``cache_dir() / "signals"``.
"""

from __future__ import annotations

import hashlib
import os
import threading
import uuid
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from harness.data import Rollout, RolloutSet
from harness.info.metrics import METRICS, check_metrics
from harness.info.projection import Projection
from harness.info.windows import apply_warmup, check_warmup, check_window, windowed_metrics

_CACHE_VERSION = "signals-v1"


class SignalCache:
    """A folder of cached metric arrays keyed by content; ``None`` folder disables caching."""

    def __init__(self, folder: str | os.PathLike[str] | None) -> None:
        self.folder = None if folder is None else Path(folder)
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()

    def path(self, key: str) -> Path | None:
        return None if self.folder is None else self.folder / key[:2] / f"{key}.npy"

    def get(self, key: str) -> np.ndarray | None:
        path = self.path(key)
        found = path is not None and path.exists()
        with self._lock:
            if found:
                self.hits += 1
            else:
                self.misses += 1
        return np.load(path) if found else None

    def put(self, key: str, values: np.ndarray) -> None:
        path = self.path(key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
        with open(tmp, "wb") as handle:
            np.save(handle, values)
        os.replace(tmp, path)


_DEFAULT_CACHES: dict[Path, SignalCache] = {}


def default_cache() -> SignalCache:
    """The cache under failbench's cache folder (``FAILBENCH_CACHE`` or ``.cache`` of the checkout).

    One instance per folder and process, so its ``hits`` and ``misses`` count every lookup there.
    """
    from harness.settings import cache_dir

    folder = cache_dir() / "signals"
    return _DEFAULT_CACHES.setdefault(folder, SignalCache(folder))


def signal_key(states: np.ndarray, actions: np.ndarray, window: int, k: int, metrics: Sequence[str]) -> str:
    """Content hash of one kernel call."""
    digest = hashlib.sha256(f"{_CACHE_VERSION}|{window}|{k}|{','.join(metrics)}|{states.shape}|{actions.shape}"
                            .encode())
    digest.update(np.ascontiguousarray(states, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(actions, dtype=np.float64).tobytes())
    return digest.hexdigest()


def rolloutset_metrics(rollouts: RolloutSet, *, window: int = 30, k: int = 5, metrics: Sequence[str] = METRICS,
                       projection: Projection | None = None, n_jobs: int | None = None,
                       cache: SignalCache | None = None, warmup: str = "full") -> list[np.ndarray]:
    """Metric arrays (T, len(metrics)) for each rollout, in order, NaN on the steps ``warmup`` does not score.

    The cache holds the growing-window rows (the kernel's output), so both
    warm-up rules share one entry. ``projection`` (fitted) maps embeddings to the space the estimators see;
    ``None`` uses the raw embeddings. ``n_jobs`` threads run the compiled
    kernel (default: all cores). ``cache`` defaults to :func:`default_cache`;
    pass ``SignalCache(None)`` to disable it.
    """
    window, k = check_window(window, k)
    metrics = check_metrics(metrics)
    check_warmup(warmup)
    cache = default_cache() if cache is None else cache

    def compute(rollout: Rollout) -> np.ndarray:
        states, actions = (projection.transform(rollout) if projection is not None
                           else (rollout.state_emb, rollout.action_emb))
        key = signal_key(states, actions, window, k, metrics)
        grown = cache.get(key)
        if grown is None:
            grown = windowed_metrics(states, actions, window=window, k=k, metrics=metrics, warmup="grow")
            cache.put(key, grown)
        return apply_warmup(grown, window, k, warmup)

    workers = n_jobs or os.cpu_count() or 1
    if workers == 1 or len(rollouts) < 2:
        return [compute(rollout) for rollout in rollouts]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(compute, rollouts))
