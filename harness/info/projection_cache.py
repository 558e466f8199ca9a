"""Fitted projections cached by content, so that the cells of a run that fit the same projection on the same
rollouts fit it once.

In a protocol matrix a learned projection is fitted many times over on identical inputs: a detector, its
summary floor and each of its ablation rows fit the same VAE on the same training rollouts with the same seed,
and every out-of-distribution cell refits it on the same test source (on v1, the summary floor, whose time is
mostly these refits, took a fifth of all cells' fitting and scoring time). A fit is a deterministic function of the projection's parameters, the seed, the arrays it reads, the
code that trains it and torch's version and thread count; the cache's key is a hash of all of them, so a hit
returns the projection a fresh fit would have made, bit for bit (its saved state holds float32 weights and the
exact scaling statistics).

The cache is off unless a :func:`projection_cache` block names a folder: the protocol runner gives each run
one (``<run>/cache/projections``), so a library user's fit never reads a stale result of other code.
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from harness.atomic import atomic_write
from harness.data import RolloutSet
from harness.info import projection as projection_module
from harness.info.projection import (
    IdentityProjection,
    Projection,
    _state_rows,
    projection_from_state,
    projection_state,
)

#: Bump when the key's layout changes.
_KEY_VERSION = 1


class ProjectionCache:
    """A folder of fitted projection states keyed by content; ``hits`` and ``misses`` count its lookups."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.hits = 0
        self.misses = 0
        self._lock = threading.Lock()

    def fit(self, projection: Projection, rollouts: RolloutSet, *, seed: int) -> Projection:
        """``projection`` fitted on ``rollouts`` with ``seed``, or the equal projection an earlier fit stored."""
        import torch

        path = self.folder / f"{fit_key(projection, rollouts, seed)}.pt"
        found = path.exists()
        with self._lock:
            self.hits += found
            self.misses += not found
        if found:
            return projection_from_state(torch.load(path, weights_only=True))
        fitted = projection.fit(rollouts, seed=seed)
        atomic_write(path, lambda staging: torch.save(projection_state(fitted), staging))
        return fitted


def fit_key(projection: Projection, rollouts: RolloutSet, seed: int) -> str:
    """Content hash of one projection fit: its kind and parameters, the seed, every array it reads (in order),
    the projection module's source, and torch's version and thread count."""
    import torch

    params = {name: value for name, value in vars(projection).items()
              if not name.startswith("_") and not name.endswith("_")}  # its hyperparameters: nothing is fitted yet
    fields = tuple(projection.state_fields)
    header = {"version": _KEY_VERSION, "kind": type(projection).__name__, "params": params, "seed": seed,
              "torch": torch.__version__, "threads": torch.get_num_threads(),
              "code": hashlib.sha256(Path(projection_module.__file__).read_bytes()).hexdigest()}
    digest = hashlib.sha256(json.dumps(header, sort_keys=True, default=str).encode())
    for rollout in rollouts:
        for values in (*_state_rows(rollout, fields), np.asarray(rollout.action_emb, dtype=np.float64)):
            digest.update(str(values.shape).encode())
            digest.update(np.ascontiguousarray(values).tobytes())
    return digest.hexdigest()


_ACTIVE: contextvars.ContextVar[ProjectionCache | None] = contextvars.ContextVar("projection_cache", default=None)


@contextmanager
def projection_cache(folder: str | os.PathLike[str] | None) -> Iterator[ProjectionCache | None]:
    """Cache projection fits in ``folder`` inside this block (``None``: no cache); yields the cache."""
    cache = None if folder is None else ProjectionCache(folder)
    token = _ACTIVE.set(cache)
    try:
        yield cache
    finally:
        _ACTIVE.reset(token)


def fit_projection(projection: Projection, rollouts: RolloutSet, *, seed: int) -> Projection:
    """Fit ``projection`` on ``rollouts``, through the active :func:`projection_cache` where there is one."""
    cache = _ACTIVE.get()
    if cache is None or isinstance(projection, IdentityProjection):  # the identity learns nothing
        return projection.fit(rollouts, seed=seed)
    return cache.fit(projection, rollouts, seed=seed)
