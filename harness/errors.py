"""Every error failbench raises on purpose, in one place (data-layer errors are re-exported)."""

from __future__ import annotations

from harness.data.errors import (
    FailbenchDataError,
    FailbenchError,
    MissingFieldError,
    NotApplicableError,
    RolloutValidationError,
    StoreError,
)

__all__ = [
    "ConfigurationError", "DuplicatePluginError", "FailbenchDataError", "FailbenchError", "MissingFieldError",
    "MonitorUnavailableError", "NotApplicableError", "NotFittedError", "PluginUnavailableError",
    "RolloutValidationError", "RunDirectoryError", "StoreError", "UnknownPluginError",
]


class ConfigurationError(FailbenchError, ValueError):
    """An argument or setting outside its domain (a count below 1, an unknown executor), or a request that
    contradicts what is already on disk (a collection whose options differ from its store's episodes)."""


class RunDirectoryError(FailbenchError, ValueError):
    """A folder that is not a finished or partial ``failbench run`` directory, or a damaged file in one."""


class UnknownPluginError(FailbenchError, KeyError):
    """No plugin is registered under the requested id."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class DuplicatePluginError(FailbenchError):
    """Two plugins registered the same id; the message names both sources."""


class PluginUnavailableError(FailbenchError, ImportError):
    """A registered plugin cannot be used here: a dependency is missing or its code fails to import."""


class NotFittedError(FailbenchError, RuntimeError):
    """A detector was asked to score before it was fitted."""


class MonitorUnavailableError(FailbenchError):
    """The detector offers no streaming monitor."""
