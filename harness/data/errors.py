"""Errors raised by the rollout data layer.

Every message names where the problem is (file, episode, field) so that a bad
rollout can be found and fixed without a debugger.
"""

from __future__ import annotations


class FailbenchError(Exception):
    """Base class of every error failbench raises on purpose (defined here, in the lowest layer, so that the
    data errors can derive from it; :mod:`harness.errors` exports it with all the others)."""


class FailbenchDataError(FailbenchError, ValueError):
    """Base class of every data-layer error."""


class RolloutValidationError(FailbenchDataError):
    """A rollout breaks the data model: non-finite values, length or dimension mismatch, duplicate id."""

    def __init__(self, problem: str, *, episode_id: str | None = None, field: str | None = None,
                 source: str | None = None) -> None:
        self.problem = problem
        self.episode_id = episode_id
        self.field = field
        self.source = source
        super().__init__(self._message())

    def _message(self) -> str:
        where = []
        if self.source:
            where.append(str(self.source))
        if self.episode_id is not None:
            where.append(f"episode {self.episode_id!r}")
        if self.field:
            where.append(f"field {self.field!r}")
        return (": ".join(where) + ": " if where else "") + self.problem

    def with_source(self, source: str) -> RolloutValidationError:
        """The same error, with the file it came from."""
        return RolloutValidationError(self.problem, episode_id=self.episode_id, field=self.field, source=source)


class NotApplicableError(FailbenchDataError):
    """A detector cannot be applied to these rollouts: a field it reads is absent, too small or of other dimensions.

    Protocols record such a cell as "n/a" with this message instead of failing the run.
    """


class MissingFieldError(RolloutValidationError, NotApplicableError):
    """A consumer (usually a detector) requires a rollout field that some episode lacks."""


class StoreError(FailbenchDataError):
    """A rollout store on disk is missing, unreadable or of an unsupported schema version."""
