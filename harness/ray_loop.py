"""The one Ray task loop that ``collect`` (episodes) and ``run`` (cells) share: bounded in flight, with
per-task timeouts, a worker's death reported as that task's failure, and a clean shutdown.

Each item is one Ray task of one CPU with no retries. At most ``workers`` tasks are in flight, so a task's
clock starts when it is submitted; one that runs past ``timeout_s`` is cancelled (its worker killed) and
reported as a :class:`TaskFailure` of kind ``timeout``, and a task whose worker died or raised is reported
as one of kind ``crash``. The caller turns a failure into its own record (an errored episode, an errored
cell), so one lost task never stops the others.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

_Item = TypeVar("_Item")
_Result = TypeVar("_Result")


@dataclass(frozen=True)
class TaskFailure:
    """A task that gave no result: ``timeout`` (cancelled after ``timeout_s``) or ``crash`` (its worker died
    or the function raised), with a one-line ``message`` and the seconds it ran."""

    kind: Literal["timeout", "crash"]
    message: str
    duration_s: float


def ray_imap(function: Callable[[_Item], _Result], items: Iterable[_Item], *, workers: int,
             timeout_s: float | None = None, address: str | None = None
             ) -> Iterator[tuple[int, _Result | TaskFailure]]:
    """``(index into items, result or TaskFailure)`` as tasks finish on Ray.

    Uses the Ray session already initialised in this process (a test's ``ray.init(num_cpus=2)``), or
    connects to ``address`` (``"auto"``, ``"ray://host:10001"``; None starts a local cluster) and shuts it
    down at the end. Tasks still in flight when the caller stops iterating are cancelled. ``timeout_s``
    None lets a task run as long as it needs.
    """
    import ray

    own = not ray.is_initialized()
    if own:
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(function)
    pending = deque(enumerate(items))
    running: dict[Any, tuple[int, float]] = {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                index, item = pending.popleft()
                running[remote.remote(item)] = (index, time.monotonic())
            wait_s = None if timeout_s is None else max(
                0.0, min(started + timeout_s for _, started in running.values()) - time.monotonic())
            done, _ = ray.wait(list(running), num_returns=1, timeout=wait_s)
            for ref in done:
                index, started = running.pop(ref)
                yield index, _result(ref, started)
            if timeout_s is None:
                continue
            for ref, (index, started) in list(running.items()):
                if time.monotonic() - started >= timeout_s:
                    ray.cancel(ref, force=True)
                    del running[ref]
                    yield index, TaskFailure("timeout", f"did not finish within {timeout_s:g} s; Ray task cancelled",
                                             time.monotonic() - started)
    finally:
        for ref in running:
            ray.cancel(ref, force=True)
        if own:
            ray.shutdown()


def _result(ref: Any, started: float) -> Any:
    import ray

    try:
        return ray.get(ref)
    except ray.exceptions.RayError as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        return TaskFailure("crash", f"Ray task failed ({type(error).__name__}): {first}", time.monotonic() - started)
