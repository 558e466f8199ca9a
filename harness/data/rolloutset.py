"""An ordered collection of rollouts that can be filtered and split without loading arrays.

A :class:`RolloutSet` keeps one :class:`EpisodeInfo` per episode and a loader
that produces the full :class:`Rollout` on demand. Sets read from a
:class:`~harness.data.store.RolloutStore` therefore filter and split by
reading Parquet footers only; arrays are read when a rollout is used.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from typing import Any, overload

import numpy as np

from harness.data.errors import MissingFieldError, RolloutValidationError
from harness.data.rollout import HEADER_FIELDS, STEP_FIELDS, EpisodeInfo, Rollout

Loader = Callable[[EpisodeInfo], Rollout]


class RolloutSet(Sequence[Rollout]):
    """Rollouts with episode-level filtering and seeded, success-stratified splits.

    Build one from rollouts in memory, ``RolloutSet([r1, r2])``, or get one from
    ``RolloutStore.read()``. Episode ids must be unique within a set.
    Iterating or indexing yields validated :class:`Rollout` objects.
    """

    def __init__(self, rollouts: Iterable[Rollout] = ()) -> None:
        by_id = {}
        for rollout in rollouts:
            if not isinstance(rollout, Rollout):
                raise TypeError(f"RolloutSet takes Rollout objects, got {type(rollout).__name__}")
            if rollout.episode_id in by_id:
                raise RolloutValidationError("appears twice in the set", episode_id=rollout.episode_id,
                                             field="episode_id")
            by_id[rollout.episode_id] = rollout
        self._infos = [r.info() for r in by_id.values()]
        self._loader: Loader = lambda info: by_id[info.episode_id]

    @classmethod
    def lazy(cls, infos: Iterable[EpisodeInfo], loader: Loader) -> RolloutSet:
        """A set whose rollouts are produced by ``loader(info)`` when first used."""
        infos = list(infos)
        counts = Counter(info.episode_id for info in infos)
        duplicate = next((eid for eid, n in counts.items() if n > 1), None)
        if duplicate is not None:
            raise RolloutValidationError("appears twice in the set", episode_id=duplicate, field="episode_id")
        new = cls.__new__(cls)
        new._infos = infos
        new._loader = loader
        return new

    def _subset(self, infos: list[EpisodeInfo]) -> RolloutSet:
        new = RolloutSet.__new__(RolloutSet)
        new._infos = infos
        new._loader = self._loader
        return new

    # -- sequence protocol -------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._infos)

    @overload
    def __getitem__(self, index: int) -> Rollout: ...

    @overload
    def __getitem__(self, index: slice) -> RolloutSet: ...

    def __getitem__(self, index: int | slice) -> Rollout | RolloutSet:
        if isinstance(index, slice):
            return self._subset(self._infos[index])
        return self._loader(self._infos[index])

    def __iter__(self) -> Iterator[Rollout]:
        for info in self._infos:
            yield self._loader(info)

    def __add__(self, other: RolloutSet) -> RolloutSet:
        if not isinstance(other, RolloutSet):
            return NotImplemented
        return RolloutSet.concat(self, other)

    def __repr__(self) -> str:
        return f"RolloutSet({len(self)} episodes, {int(self.labels().sum())} failures)"

    @staticmethod
    def concat(*sets: RolloutSet) -> RolloutSet:
        """One set holding the episodes of all ``sets``, in order; each keeps its own loader."""
        entries = [(info, s._loader) for s in sets for info in s._infos]
        loaders = {info.episode_id: loader for info, loader in entries}
        return RolloutSet.lazy([info for info, _ in entries], lambda info: loaders[info.episode_id](info))

    # -- episode-level views -------------------------------------------------------------
    @property
    def infos(self) -> list[EpisodeInfo]:
        """The :class:`EpisodeInfo` of every episode, in order."""
        return list(self._infos)

    @property
    def episode_ids(self) -> list[str]:
        return [info.episode_id for info in self._infos]

    def labels(self) -> np.ndarray:
        """Failure labels, 1 = failed episode, as an int array aligned with the set."""
        return np.array([int(not info.success) for info in self._infos], dtype=np.int64)

    def lengths(self) -> np.ndarray:
        """Episode lengths T, aligned with the set."""
        return np.array([info.length for info in self._infos], dtype=np.int64)

    def load(self) -> RolloutSet:
        """An in-memory copy: every rollout read once, so later passes cost no I/O."""
        return RolloutSet(list(self))

    # -- filtering -------------------------------------------------------------------------
    def filter(self, predicate: Callable[[EpisodeInfo], bool] | None = None, **fields: Any) -> RolloutSet:
        """Episodes whose header fields match.

        Each keyword names a field of :class:`EpisodeInfo` (``policy``, ``env``,
        ``task``, ``domain``, ``seed``, ``success``, ``failure_mode``, ...). A
        scalar value must equal the field; a list, tuple or set means "any of".
        ``predicate`` is an extra test on the :class:`EpisodeInfo`.
        """
        unknown = sorted(set(fields) - set(HEADER_FIELDS) - {"length"})
        if unknown:
            raise ValueError(f"cannot filter on unknown field(s) {unknown}; known: {list(HEADER_FIELDS)}")
        tests = {name: _matcher(value) for name, value in fields.items()}
        kept = [info for info in self._infos
                if all(test(getattr(info, name)) for name, test in tests.items())
                and (predicate is None or predicate(info))]
        return self._subset(kept)

    def successes(self) -> RolloutSet:
        return self.filter(success=True)

    def failures(self) -> RolloutSet:
        return self.filter(success=False)

    # -- splitting ---------------------------------------------------------------------------
    def split(self, fractions: Sequence[float] = (0.6, 0.2, 0.2), *, seed: int = 0,
              stratify: bool = True) -> tuple[RolloutSet, ...]:
        """Split by episode into ``len(fractions)`` disjoint sets.

        With ``stratify`` the success/failure ratio is kept in every part.
        Within each stratum episodes are ordered by id and then shuffled with
        ``seed``, so the split depends only on the episodes, not on the order
        they were stored in. Counts are allotted by largest remainder, so every
        episode lands in exactly one part.
        """
        fractions = [float(f) for f in fractions]
        if not fractions or any(f < 0 for f in fractions) or not np.isclose(sum(fractions), 1.0):
            raise ValueError(f"fractions must be non-negative and sum to 1, got {fractions}")
        strata = ([self.successes()._infos, self.failures()._infos] if stratify else [self._infos])
        rng = np.random.default_rng(seed)
        parts: list[list[EpisodeInfo]] = [[] for _ in fractions]
        for stratum in strata:
            ordered = sorted(stratum, key=lambda info: info.episode_id)
            shuffled = [ordered[i] for i in rng.permutation(len(ordered))]
            start = 0
            for part, count in zip(parts, _allot(len(shuffled), fractions)):
                part.extend(shuffled[start:start + count])
                start += count
        return tuple(self._subset(sorted(part, key=lambda info: info.episode_id)) for part in parts)

    # -- checks consumers run -------------------------------------------------------------------
    def require(self, fields: Iterable[str], *, by: str) -> None:
        """Check that every episode has ``fields`` with one per-step shape each.

        ``by`` names the consumer (a detector id) so the error says who needs
        the field. Raises :class:`MissingFieldError` or
        :class:`RolloutValidationError` naming the episode and the field.
        """
        for name in fields:
            if name not in STEP_FIELDS:
                raise ValueError(f"{by} requires unknown field {name!r}; rollout fields are {list(STEP_FIELDS)}")
            missing = next((info for info in self._infos if not info.has(name)), None)
            if missing is not None:
                raise MissingFieldError(f"is required by {by} but missing", episode_id=missing.episode_id,
                                        field=name)
            self.shape(name)

    def shape(self, field_name: str) -> tuple[int, ...]:
        """The per-step shape of ``field_name``, which must agree across the set."""
        present = [info for info in self._infos if info.has(field_name)]
        if not present:
            raise MissingFieldError("is missing from every episode of the set", field=field_name)
        first = present[0].shapes[field_name]
        for info in present[1:]:
            if info.shapes[field_name] != first:
                raise RolloutValidationError(
                    f"has per-step shape {info.shapes[field_name]} but episode {present[0].episode_id!r} "
                    f"has {first} in the same set", episode_id=info.episode_id, field=field_name)
        return first


def _matcher(value: Any) -> Callable[[Any], bool]:
    if isinstance(value, Collection) and not isinstance(value, (str, bytes)):
        allowed = set(value)
        return lambda field_value: field_value in allowed
    return lambda field_value: field_value == value


def _allot(n: int, fractions: Sequence[float]) -> list[int]:
    exact = np.asarray(fractions) * n
    counts = np.floor(exact).astype(int)
    remainder_order = np.argsort(-(exact - counts), kind="stable")
    for i in remainder_order[: n - counts.sum()]:
        counts[i] += 1
    return counts.tolist()


def same_rollouts(a: RolloutSet, b: RolloutSet) -> bool:
    """Whether two sets hold the same episodes with equal headers and float32-equal arrays."""
    if a.episode_ids != b.episode_ids:
        return False
    for left, right in zip(a, b):
        if left.info() != right.info():
            return False
        for name in STEP_FIELDS:
            x, y = getattr(left, name), getattr(right, name)
            if (x is None) != (y is None) or (x is not None and not np.array_equal(
                    x.astype(np.float32), y.astype(np.float32))):
                return False
    return True
