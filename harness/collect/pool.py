"""A crash-isolating pool of episode workers.

Each worker is a separate process (``spawn``, so no simulator state is ever
forked) that keeps its environments between episodes, keyed by
:meth:`EpisodeSpec.env_key`, so an expensive simulator is built once per
worker. A worker that dies (a simulator segfault, ``SIGKILL``) or runs past
the per-episode timeout is killed and replaced; its episode is reported as
errored, never as a failure, and the run goes on. :func:`summarize_errors`
counts what went wrong.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import signal
import time
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from harness.collect.episode import EpisodeResult, EpisodeSpec, run_episode
from harness.errors import ConfigurationError

#: How many distinct environments a worker keeps open at once.
MAX_ENVS_PER_WORKER = 2


class EnvCache:
    """The environments one process keeps open between episodes, keyed by :meth:`EpisodeSpec.env_key`.

    At most :data:`MAX_ENVS_PER_WORKER` stay open (the oldest is closed
    first); an environment whose episode errored is closed and rebuilt next
    time. Pool workers and Ray tasks (:mod:`harness.collect.ray_executor`) share it.
    """

    def __init__(self) -> None:
        self._envs: dict[tuple[str, str], Any] = {}

    def run(self, spec: EpisodeSpec) -> EpisodeResult:
        """Run ``spec`` in a cached environment (built on first use)."""
        key = spec.env_key()
        env = self._envs.get(key)
        if env is None:
            try:
                env = spec.make_env()
            except Exception:
                return run_episode(spec)  # reports the construction error as an errored result
            while len(self._envs) >= MAX_ENVS_PER_WORKER:
                _close_quietly(self._envs.pop(next(iter(self._envs))))
            self._envs[key] = env
        result = run_episode(spec, env=env)
        if result.errored:
            _close_quietly(self._envs.pop(key))
        return result

    def close(self) -> None:
        for env in self._envs.values():
            _close_quietly(env)
        self._envs.clear()


def _worker_main(conn: multiprocessing.connection.Connection) -> None:
    envs = EnvCache()
    while True:
        message = conn.recv()
        if message is None:
            break
        index, spec = message
        conn.send((index, envs.run(spec)))
    envs.close()


def _close_quietly(env: Any) -> None:
    try:
        env.close()
    except Exception:  # an env that just failed may not close cleanly; it is discarded either way
        pass


@dataclass
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    job: tuple[int, EpisodeSpec, float] | None = None  # index, spec, start time


class EpisodePool:
    """Runs episodes in ``workers`` processes, each episode within ``timeout_s`` seconds.

    Use it as a context manager, or call :meth:`close`. :meth:`imap` yields
    ``(index, result)`` as episodes finish; :meth:`run` returns results in
    spec order. ``restarts`` counts replaced workers.
    """

    def __init__(self, workers: int = 2, *, timeout_s: float = 300.0) -> None:
        if workers < 1:
            raise ConfigurationError(f"workers must be >= 1, got {workers}")
        if timeout_s <= 0:
            raise ConfigurationError(f"timeout_s must be > 0, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.restarts = 0
        self._context = multiprocessing.get_context("spawn")
        self._workers = [self._start() for _ in range(workers)]

    def _start(self) -> _Worker:
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_worker_main, args=(child,), daemon=True)
        process.start()
        child.close()
        return _Worker(process, parent)

    def worker_pids(self) -> list[int]:
        """The process ids of the current workers."""
        return [worker.process.pid for worker in self._workers if worker.process.pid is not None]

    def run(self, specs: Iterable[EpisodeSpec]) -> list[EpisodeResult]:
        """Every episode's result, in the order of ``specs``."""
        specs = list(specs)
        results: list[EpisodeResult | None] = [None] * len(specs)
        for index, result in self.imap(specs):
            results[index] = result
        return [result for result in results if result is not None]

    def imap(self, specs: Iterable[EpisodeSpec]) -> Iterator[tuple[int, EpisodeResult]]:
        """``(index into specs, result)`` for each episode, as soon as it finishes or errors."""
        pending = deque(enumerate(specs))
        while pending or any(worker.job for worker in self._workers):
            for worker in self._workers:
                if worker.job is None and pending:
                    index, spec = pending.popleft()
                    worker.job = (index, spec, time.monotonic())
                    worker.conn.send((index, spec))
            busy = [worker for worker in self._workers if worker.job is not None]
            deadline = min(job_start + self.timeout_s for _, _, job_start in (w.job for w in busy))
            multiprocessing.connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy],
                                            timeout=max(0.0, deadline - time.monotonic()))
            for worker in busy:
                outcome = self._collect(worker)
                if outcome is not None:
                    yield outcome

    def _collect(self, worker: _Worker) -> tuple[int, EpisodeResult] | None:
        assert worker.job is not None
        index, spec, started = worker.job
        elapsed = time.monotonic() - started
        try:
            if worker.conn.poll():
                received_index, result = worker.conn.recv()
                worker.job = None
                return received_index, result
        except (EOFError, OSError):
            pass
        if worker.process.is_alive() and elapsed < self.timeout_s:
            return None
        if worker.process.is_alive():
            error = EpisodeResult.failed_to_run(
                spec, "timeout", f"episode did not finish within {self.timeout_s:g} s; worker killed", elapsed)
        else:
            error = EpisodeResult.failed_to_run(
                spec, "crash", f"worker process died ({_describe_exit(worker.process.exitcode)})", elapsed)
        self._replace(worker)
        return index, error

    def _replace(self, worker: _Worker) -> None:
        if worker.process.is_alive():
            os.kill(worker.process.pid, signal.SIGKILL)
        worker.process.join()
        worker.conn.close()
        fresh = self._start()
        worker.process, worker.conn, worker.job = fresh.process, fresh.conn, None
        self.restarts += 1

    def close(self) -> None:
        """Stop the workers (busy ones are killed)."""
        for worker in self._workers:
            try:
                if worker.job is None:
                    worker.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for worker in self._workers:
            worker.process.join(timeout=5)
            if worker.process.is_alive():
                os.kill(worker.process.pid, signal.SIGKILL)
                worker.process.join()
            worker.conn.close()

    def __enter__(self) -> EpisodePool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        return f"killed by signal {signal.Signals(-code).name}"
    return f"exit code {code}"


@dataclass
class ErrorSummary:
    """How many episodes errored, by kind, with the first error text of each distinct message."""

    total: int
    errored: int
    by_kind: dict[str, int] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        if not self.errored:
            return f"{self.total} episodes, no errors"
        kinds = ", ".join(f"{count} {kind}" for kind, count in sorted(self.by_kind.items()))
        return "\n".join([f"{self.errored} of {self.total} episodes errored ({kinds}):",
                          *(f"  - {example}" for example in self.examples)])


def summarize_errors(results: Iterable[EpisodeResult], *, max_examples: int = 5) -> ErrorSummary:
    """Count errored episodes by kind and keep a few distinct error messages (first line of each)."""
    results = list(results)
    errored = [result for result in results if result.errored]
    examples: list[str] = []
    for result in errored:
        line = f"{result.env_id} seed {result.seed}: {(result.error or '').splitlines()[0]}"
        if len(examples) < max_examples and line.split(": ", 1)[1] not in {e.split(": ", 1)[1] for e in examples}:
            examples.append(line)
    return ErrorSummary(len(results), len(errored), dict(Counter(result.error_kind or "?" for result in errored)),
                        examples)
