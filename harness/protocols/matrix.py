"""The protocol matrix: a TOML file naming stores, protocols, detectors (with parameter sweeps), seeds and α.

```toml
name = "small"
seeds = [0, 1, 2]
alphas = [0.05, 0.1, 0.2]

[stores]
main = "stores/bench"                 # relative to this file

[[protocols]]
name = "id-act"
kind = "in-domain"                    # one of harness.protocols.splits.KINDS, e.g. cross-model
store = "main"
source = { policy = "lerobot-act" }

[[protocols]]
name = "act-to-diffusion"
kind = "cross-model"
store = "main"
source = { policy = "lerobot-act" }
target = { policy = "lerobot-diffusion" }

[[protocols]]
name = "unseen-tasks"
kind = "unseen-task"                  # tests on tasks held out of training, one fold per seed
store = "main"
source = { policy = "lerobot-act-ml10" }
folds = 3

[[detectors]]
id = "var"
params = { hidden_size = 64 }
null = ["clip"]                             # parameters set to None (TOML has no null): no clipping
sweep = { window = [20, 30] }               # one cell per value (per combination of several)
protocols = ["id-act"]                      # optional: only under these protocols
```

:func:`load_matrix` validates it (unknown keys, unknown detector ids,
undefined stores, duplicate names, α outside (0, 1), filter keys that are
no episode field, and detector parameters or sweep keys the detector does
not take are errors naming the place; every detector variant is built
once), and :func:`expand` lists its cells: protocol × detector × sweep
combination × seed.
"""

from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from harness.errors import FailbenchError
from harness.protocols.splits import KINDS, Protocol


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ProtocolConfig(_Strict):
    name: str
    kind: str
    store: str
    source: dict[str, Any] = Field(default_factory=dict)
    target: dict[str, Any] = Field(default_factory=dict)
    fractions: tuple[float, ...] = ()
    folds: int | None = None

    @field_validator("kind")
    @classmethod
    def _known_kind(cls, kind: str) -> str:
        if kind not in KINDS:
            raise ValueError(f"unknown protocol kind {kind!r}; choose from {list(KINDS)}")
        return kind

    @field_validator("source", "target")
    @classmethod
    def _known_fields(cls, filters: dict[str, Any]) -> dict[str, Any]:
        """Filter keys must be episode header fields, so a typo fails here rather than in every cell."""
        from harness.data import HEADER_FIELDS

        unknown = sorted(set(filters) - set(HEADER_FIELDS) - {"length"})
        if unknown:
            raise ValueError(f"unknown episode field(s) {unknown} to filter on; known: {list(HEADER_FIELDS)}")
        return filters

    def protocol(self) -> Protocol:
        return Protocol(self.name, self.kind, dict(self.source), dict(self.target), tuple(self.fractions),
                        self.folds)


class DetectorConfig(_Strict):
    id: str
    label: str | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    #: Parameters set to None for every cell (TOML has no null), e.g. ``null = ["memory_horizon"]``.
    null: list[str] = Field(default_factory=list)
    sweep: dict[str, list[Any]] = Field(default_factory=dict)
    #: Protocol names this detector runs under (default: all of them); ablations and sweeps use a few.
    protocols: list[str] | None = None

    @field_validator("id")
    @classmethod
    def _registered(cls, detector_id: str) -> str:
        from harness import registered

        known = registered("detectors")
        if detector_id not in known:
            raise ValueError(f"unknown detector {detector_id!r}; registered: {', '.join(known)}")
        return detector_id

    @model_validator(mode="after")
    def _fixed_and_swept_are_separate(self) -> DetectorConfig:
        for first, second, names in (("params", "swept", set(self.params) & set(self.sweep)),
                                     ("null", "set in params", set(self.null) & set(self.params)),
                                     ("null", "swept", set(self.null) & set(self.sweep))):
            if names:
                raise ValueError(f"detector {self.id!r}: {sorted(names)} are both fixed in {first} and {second}")
        empty = [name for name, values in self.sweep.items() if not values]
        if empty:
            raise ValueError(f"detector {self.id!r}: sweep of {empty} has no values")
        return self

    @model_validator(mode="after")
    def _variants_build(self) -> DetectorConfig:
        """Build every variant once, so that a misspelt parameter or a bad value fails at load time, naming
        the variant, rather than turning each of its cells into an error."""
        from harness import make_detector
        from harness.errors import PluginUnavailableError
        from harness.registry import default_registry

        try:
            accepted = _parameter_names(default_registry().resolve("detectors", self.id))
        except PluginUnavailableError as error:
            raise ValueError(str(error)) from None
        for label, params in self.variants():
            unknown = sorted(set(params) - accepted) if accepted is not None else []
            if unknown:
                raise ValueError(f"detector {label!r}: unknown parameter(s) {unknown}; {self.id!r} takes "
                                 f"{sorted(accepted)}")
            try:
                make_detector(self.id, **params)
            except (TypeError, ValueError) as error:
                raise ValueError(f"detector {label!r} cannot be built with {params}: {error}") from None
        return self

    def variants(self) -> list[tuple[str, dict[str, Any]]]:
        """(label, parameters) of each sweep combination."""
        names = sorted(self.sweep)
        out = []
        for values in itertools.product(*(self.sweep[name] for name in names)):
            swept = dict(zip(names, values))
            base = self.label or self.id
            label = base + ("[" + ",".join(f"{k}={v}" for k, v in swept.items()) + "]" if swept else "")
            out.append((label, {**self.params, **dict.fromkeys(self.null), **swept}))
        return out


def _parameter_names(factory: Any) -> set[str] | None:
    """The keyword parameters a detector factory takes; None where it takes any (``**kwargs``) or cannot say."""
    try:
        parameters = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(parameter.kind is parameter.VAR_KEYWORD for parameter in parameters):
        return None
    return {parameter.name for parameter in parameters
            if parameter.kind in (parameter.POSITIONAL_OR_KEYWORD, parameter.KEYWORD_ONLY)}


class Matrix(_Strict):
    """A validated protocol matrix; ``root`` is the folder store paths are relative to."""

    name: str
    seeds: list[int] = Field(default_factory=lambda: [0, 1, 2], min_length=1)
    alphas: list[float] = Field(default_factory=lambda: [0.05, 0.1, 0.2], min_length=1)
    stores: dict[str, str]
    protocols: list[ProtocolConfig] = Field(min_length=1)
    detectors: list[DetectorConfig] = Field(min_length=1)
    root: Path = Path(".")

    @field_validator("alphas")
    @classmethod
    def _alphas_in_range(cls, alphas: list[float]) -> list[float]:
        bad = [a for a in alphas if not 0 < a < 1]
        if bad:
            raise ValueError(f"alphas must lie in (0, 1), got {bad}")
        return alphas

    @model_validator(mode="after")
    def _references(self) -> Matrix:
        for protocol in self.protocols:
            if protocol.store not in self.stores:
                raise ValueError(f"protocol {protocol.name!r} uses store {protocol.store!r}, which [stores] does not "
                                 f"define (defined: {sorted(self.stores)})")
            protocol.protocol()  # the protocol's own checks
        names = [p.name for p in self.protocols]
        for detector in self.detectors:
            unknown = sorted(set(detector.protocols or ()) - set(names))
            if unknown:
                raise ValueError(f"detector {detector.label or detector.id!r} names protocols {unknown} that the "
                                 f"matrix does not define (defined: {names})")
        labels = [label for d in self.detectors for label, _ in d.variants()]
        for kind, values in (("protocol name", names), ("detector label", labels)):
            duplicates = sorted({v for v in values if values.count(v) > 1})
            if duplicates:
                raise ValueError(f"duplicate {kind}s {duplicates}; give each a distinct name or label")
        return self

    def store_path(self, store: str) -> Path:
        path = Path(self.stores[store])
        return path if path.is_absolute() else self.root / path

    def config_hash(self) -> str:
        """A short hash of the matrix contents (without its location)."""
        text = json.dumps(self.model_dump(mode="json", exclude={"root"}), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


class MatrixError(FailbenchError, ValueError):
    """A matrix file that cannot be read or does not validate; the message names the file and the place."""


def load_matrix(path: str | Path) -> Matrix:
    """Read and validate a matrix TOML file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise MatrixError(f"{path}: no such matrix file") from None
    except tomllib.TOMLDecodeError as error:
        raise MatrixError(f"{path}: not valid TOML: {error}") from None
    try:
        return Matrix(**data, root=path.resolve().parent)
    except ValidationError as error:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'matrix'}: {e['msg'].removeprefix('Value error, ')}"
                             for e in error.errors())
        raise MatrixError(f"{path}: {problems}") from None


@dataclass(frozen=True)
class Cell:
    """One unit of work: a detector variant under a protocol at a seed."""

    protocol: ProtocolConfig
    detector_id: str
    detector_label: str
    params: dict[str, Any]
    seed: int
    alphas: tuple[float, ...]

    @property
    def slot(self) -> tuple[str, str, int]:
        """What a run folder holds one result for: (protocol, detector label, seed). A cell of another key in
        the same slot is an older configuration, episodes or code, and is superseded."""
        return self.protocol.name, self.detector_label, self.seed

    def key(self, store_fingerprint: str, provenance: dict[str, Any]) -> str:
        """A content key: the same configuration on the same stored episodes, run by the same code (the
        detector plugin's and failbench's, as :mod:`harness.provenance` hashes them), gives the same key."""
        text = json.dumps({"protocol": self.protocol.model_dump(mode="json"), "detector": self.detector_id,
                           "params": self.params, "seed": self.seed, "alphas": list(self.alphas),
                           "store": store_fingerprint, "provenance": provenance}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(matrix: Matrix) -> list[Cell]:
    """Every cell of the matrix, in a stable order."""
    return [Cell(protocol, detector.id, label, params, seed, tuple(matrix.alphas))
            for protocol in matrix.protocols
            for detector in matrix.detectors
            if detector.protocols is None or protocol.name in detector.protocols
            for label, params in detector.variants()
            for seed in matrix.seeds]
