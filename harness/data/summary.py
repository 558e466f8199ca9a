"""Aggregate views of a RolloutSet, for `failbench inspect` and reports; reads headers only."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from harness.data.rolloutset import RolloutSet


@dataclass(frozen=True)
class SourceSummary:
    """Episodes of one (policy, env, domain) source."""

    policy: str
    env: str
    domain: str
    episodes: int
    successes: int
    mean_length: float
    shapes: dict[str, tuple[int, ...]]
    failure_modes: dict[str, int]
    embedding_rates: tuple[str, ...] = ()

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes


def summarize(rollouts: RolloutSet) -> list[SourceSummary]:
    """One :class:`SourceSummary` per (policy, env, domain), sorted by those keys.

    ``shapes`` lists each step field's per-step shape; a field whose shape
    differs between episodes of the source is shown with the first shape
    seen and flagged by :meth:`RolloutSet.shape` when a consumer requires it.
    ``embedding_rates`` are the distinct :func:`embedding_rate` texts of its
    episodes, in order of first appearance.
    """
    groups = defaultdict(list)
    for info in rollouts.infos:
        groups[(info.policy, info.env, info.domain)].append(info)
    summaries = []
    for (policy, env, domain), infos in sorted(groups.items()):
        shapes: dict[str, tuple[int, ...]] = {}
        for info in infos:
            for name, shape in info.shapes.items():
                shapes.setdefault(name, shape)
        modes = Counter(info.failure_mode or "unlabelled" for info in infos if not info.success)
        summaries.append(SourceSummary(
            policy=policy, env=env, domain=domain, episodes=len(infos),
            successes=sum(info.success for info in infos),
            mean_length=sum(info.length for info in infos) / len(infos),
            shapes=shapes, failure_modes=dict(sorted(modes.items())),
            embedding_rates=tuple(dict.fromkeys(embedding_rate(info.meta) for info in infos)),
        ))
    return summaries


def embedding_rate(meta: Mapping[str, Any] | None) -> str:
    """How often an episode's embeddings were computed, from its meta's ``embedding_rate``, in one line.

    ``"per step"`` when both fields say so, ``"state_emb: …; action_emb: …"``
    when they differ, ``"unrecorded"`` for episodes collected before the
    collector recorded it (or built in code).
    """
    rates = (meta or {}).get("embedding_rate")
    if not rates:
        return "unrecorded"
    if len(set(rates.values())) == 1:
        return next(iter(rates.values()))
    return "; ".join(f"{name}: {text}" for name, text in rates.items())
