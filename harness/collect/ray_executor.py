"""Episodes as Ray tasks: the same results as :class:`~harness.collect.EpisodePool`, on a local or remote Ray cluster.

The loop (in flight, timeouts, shutdown) is the one :mod:`harness.ray_loop` shares with ``failbench run``.
Ray worker processes are reused, so each keeps its environments in an :class:`~harness.collect.EnvCache` and
loads each policy checkpoint once. An episode cancelled after ``timeout_s`` is reported as a ``timeout``, and
one whose worker died as a ``crash``, as in the pool.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from harness.collect.episode import EpisodeResult, EpisodeSpec
from harness.collect.pool import EnvCache
from harness.ray_loop import TaskFailure
from harness.ray_loop import ray_imap as ray_task_imap

_ENVS: EnvCache | None = None


def _run_cached(spec: EpisodeSpec) -> EpisodeResult:
    global _ENVS
    if _ENVS is None:
        _ENVS = EnvCache()
    return _ENVS.run(spec)


def ray_imap(specs: Iterable[EpisodeSpec], *, workers: int, timeout_s: float = 300.0,
             address: str | None = None) -> Iterator[tuple[int, EpisodeResult]]:
    """``(index into specs, result)`` as episodes finish on Ray (see :func:`harness.ray_loop.ray_imap` for
    ``address``); a lost task is that episode's errored result."""
    specs = list(specs)
    for index, result in ray_task_imap(_run_cached, specs, workers=workers, timeout_s=timeout_s, address=address):
        if isinstance(result, TaskFailure):
            result = EpisodeResult.failed_to_run(specs[index], result.kind, result.message,
                                                 result.duration_s)
        yield index, result
