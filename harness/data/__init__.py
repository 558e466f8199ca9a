"""The rollout data model (Rollout, RolloutSet) and its on-disk form (RolloutStore).

This package imports nothing else of failbench but the stdlib-only :mod:`harness.atomic`, so every other
part may depend on it.
"""

from harness.data.errors import (
    FailbenchDataError,
    MissingFieldError,
    NotApplicableError,
    RolloutValidationError,
    StoreError,
)
from harness.data.rollout import (
    HEADER_FIELDS,
    OPTIONAL_STEP_FIELDS,
    REQUIRED_STEP_FIELDS,
    STEP_FIELD_NDIM,
    STEP_FIELDS,
    EpisodeInfo,
    Rollout,
)
from harness.data.rolloutset import RolloutSet, same_rollouts
from harness.data.store import SCHEMA_VERSION, RolloutStore

__all__ = [
    "HEADER_FIELDS", "OPTIONAL_STEP_FIELDS", "REQUIRED_STEP_FIELDS", "SCHEMA_VERSION", "STEP_FIELDS",
    "STEP_FIELD_NDIM", "EpisodeInfo", "FailbenchDataError", "MissingFieldError", "NotApplicableError", "Rollout", "RolloutSet",
    "RolloutStore", "RolloutValidationError", "StoreError", "same_rollouts",
]
