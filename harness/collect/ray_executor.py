"""Episodes as Ray tasks: the same results as :class:`~harness.collect.EpisodePool`, on a local or remote Ray cluster.

Each episode is one task (one CPU, no retries). Ray worker processes are
reused, so each keeps its environments in an :class:`~harness.collect.EnvCache`
and loads each policy checkpoint once. At most ``workers`` tasks are in flight,
so an episode's clock starts when it is submitted; one that runs past
``timeout_s`` is cancelled (its worker killed) and reported as a ``timeout``,
and a task whose worker died is reported as a ``crash``, as in the pool.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

from harness.collect.episode import EpisodeResult, EpisodeSpec
from harness.collect.pool import EnvCache

_ENVS: EnvCache | None = None


def _run_cached(spec: EpisodeSpec) -> EpisodeResult:
    global _ENVS
    if _ENVS is None:
        _ENVS = EnvCache()
    return _ENVS.run(spec)


def ray_imap(specs: Iterable[EpisodeSpec], *, workers: int, timeout_s: float = 300.0,
             address: str | None = None) -> Iterator[tuple[int, EpisodeResult]]:
    """``(index into specs, result)`` as episodes finish on Ray.

    Uses the Ray session already initialised in this process (a test's
    ``ray.init(num_cpus=2)``), or connects to ``address`` (``"auto"``,
    ``"ray://host:10001"``; None starts a local cluster) and disconnects at the end.
    """
    import ray

    own = not ray.is_initialized()
    if own:
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    task = ray.remote(num_cpus=1, max_retries=0)(_run_cached)
    pending = deque(enumerate(specs))
    running: dict[Any, tuple[int, EpisodeSpec, float]] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                index, spec = pending.popleft()
                running[task.remote(spec)] = (index, spec, time.monotonic())
            deadline = min(started + timeout_s for _, _, started in running.values())
            done, _ = ray.wait(list(running), num_returns=1, timeout=max(0.0, deadline - time.monotonic()))
            for ref in done:
                index, spec, started = running.pop(ref)
                yield index, _result(ref, spec, started)
            for ref, (index, spec, started) in list(running.items()):
                if time.monotonic() - started >= timeout_s:
                    ray.cancel(ref, force=True)
                    del running[ref]
                    yield index, EpisodeResult.failed_to_run(
                        spec, "timeout", f"episode did not finish within {timeout_s:g} s; Ray task cancelled",
                        time.monotonic() - started)
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
        if own:
            ray.shutdown()


def _result(ref: Any, spec: EpisodeSpec, started: float) -> EpisodeResult:
    import ray

    try:
        return ray.get(ref)
    except ray.exceptions.RayError as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        return EpisodeResult.failed_to_run(spec, "crash", f"Ray task failed ({type(error).__name__}): {first}",
                                           time.monotonic() - started)
