"""Protocols: how a set of stored rollouts becomes train, calibration and test sets.

* ``in-domain``: one source (filters such as policy, env, task); episodes
  split into train / calibration / test, stratified by success and seeded.
* ``cross-model``: train and calibrate on one policy's rollouts, test on another's.
* ``sim-to-real``: train and calibrate on a source domain, test on a target
  domain. A simulated target is labelled "sim-to-sim (cross-simulator)".
* ``cross-task``: train and calibrate on some tasks, test on unseen ones.
* ``cross-embodiment``: train and calibrate on one robot's rollouts (e.g. the
  Panda tasks of ManiSkill and PyBullet), test on another's (e.g. ALOHA), whose
  state, actions and so embeddings have other sizes. The two sides may share
  no environment. Detectors bound to one embedding dimensionality report
  "n/a" with the reason; the others are scored as usual.
* ``unseen-task``: SAFE's protocol over many tasks. The source's tasks (the
  episodes' ``task`` field) are dealt into ``folds`` groups; at seed s, group
  ``s % folds`` of the deal seeded with ``s // folds`` is held out: the test set is every
  source episode of those tasks, and train and calibration are split from the
  others, so no held-out task reaches the detector before its test. Seeds
  0 .. folds − 1 hold each task out once. :attr:`Split.held_out_tasks` names them.

All but ``in-domain`` are out-of-distribution (``ood``): the runner gives their
detectors the parameters their plugins declare for such protocols
(``PluginSpec.ood_params``; the built-ins: networks at hidden size 32, and
Tri-Info's projections fitted on the target policy's own rollouts). Calibration sets keep their failures; the harness
calibrates on their successes.

A conformal threshold at small α needs a minimum number of calibration
successes (27 for the band rule at α = 0.05). ``split(...,
min_calibration_successes=n)`` tops the calibration set up to ``n`` successes
with successes drawn (seeded) from the training set, never taking more than
half of the training successes; the move is recorded in
:attr:`Split.moved_to_calibration`. Where even that cannot reach ``n``, the
α that needs it is reported n/a.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.data import RolloutSet

KINDS = ("in-domain", "cross-model", "sim-to-real", "cross-task", "cross-embodiment", "unseen-task")
#: The kinds whose test side comes from the source (no target filters).
_SOURCE_ONLY = ("in-domain", "unseen-task")
#: How many task folds an ``unseen-task`` protocol makes unless it says.
DEFAULT_FOLDS = 3


@dataclass(frozen=True)
class Split:
    """The three sets of one protocol at one seed."""

    train: RolloutSet
    calibration: RolloutSet
    test: RolloutSet
    moved_to_calibration: int = 0
    held_out_tasks: tuple[str, ...] = ()


@dataclass(frozen=True)
class Protocol:
    """A protocol: its kind, the episode filters of its source (train) and target (test) sides, and fractions.

    ``source`` and ``target`` are :meth:`RolloutSet.filter` keywords
    (``{"policy": "lerobot-act", "env": "maniskill:PickCube-v1"}``); a list
    value means "any of". For ``in-domain`` and ``unseen-task`` the test set
    comes from the source (they take no target). ``fractions`` splits the source: (train, calibration,
    test) in-domain, (train, calibration) otherwise. ``folds`` is the number
    of task groups of an ``unseen-task`` protocol (default :data:`DEFAULT_FOLDS`; other kinds take none).
    """

    name: str
    kind: str
    source: dict[str, Any] = field(default_factory=dict)
    target: dict[str, Any] = field(default_factory=dict)
    fractions: tuple[float, ...] = ()
    folds: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"protocol {self.name!r}: unknown kind {self.kind!r}; choose from {KINDS}")
        if self.kind not in _SOURCE_ONLY and not self.target:
            raise ValueError(f"protocol {self.name!r}: a {self.kind} protocol needs target filters")
        if self.kind == "unseen-task":
            if self.target:
                raise ValueError(f"protocol {self.name!r}: an unseen-task protocol tests on the source's held-out "
                                 f"tasks; give it source filters only, not target {self.target}")
            object.__setattr__(self, "folds", DEFAULT_FOLDS if self.folds is None else int(self.folds))
            if self.folds < 2:
                raise ValueError(f"protocol {self.name!r}: an unseen-task protocol needs folds >= 2, got {self.folds}")
        elif self.folds is not None:
            raise ValueError(f"protocol {self.name!r}: folds applies to unseen-task protocols only, not {self.kind}")
        if not self.fractions:
            object.__setattr__(self, "fractions", (0.6, 0.2, 0.2) if self.kind == "in-domain" else (0.75, 0.25))
        expected = 3 if self.kind == "in-domain" else 2
        if len(self.fractions) != expected:
            raise ValueError(f"protocol {self.name!r}: {self.kind} takes {expected} fractions, got {self.fractions}")

    @property
    def ood(self) -> bool:
        """Whether the test side comes from another policy, domain or task than the training side."""
        return self.kind != "in-domain"

    def label(self, rollouts: RolloutSet) -> str:
        """The name shown in tables; a sim-to-real protocol whose target is simulated says so."""
        if self.kind == "sim-to-real":
            target = rollouts.filter(**self.target)
            if target.infos and all(info.domain.startswith("sim") for info in target.infos):
                return f"{self.name} (sim-to-sim, cross-simulator)"
        return self.name

    def split(self, rollouts: RolloutSet, seed: int, *, min_calibration_successes: int = 0) -> Split:
        """The train, calibration and test sets at ``seed``; errors name the protocol and the empty side."""
        split = self._split(rollouts, seed)
        return _top_up(split, min_calibration_successes, seed)

    def _split(self, rollouts: RolloutSet, seed: int) -> Split:
        source = self._side(rollouts, self.source, "source")
        if self.kind == "in-domain":
            train, calibration, test = source.split(self.fractions, seed=seed)
        elif self.kind == "unseen-task":
            return self._unseen_task_split(source, seed)
        else:
            train, calibration = source.split(self.fractions, seed=seed)
            test = self._side(rollouts, self.target, "target")
            overlap = set(train.episode_ids) & set(test.episode_ids)
            if overlap:
                raise ValueError(f"protocol {self.name!r}: source and target share {len(overlap)} episodes "
                                 f"(e.g. {sorted(overlap)[0]!r}); make the filters disjoint")
            if self.kind == "cross-embodiment":
                self._check_embodiments(source, test)
        return Split(train, calibration, test)

    def held_out_tasks(self, tasks: Sequence[str], seed: int) -> tuple[str, ...]:
        """The tasks an ``unseen-task`` protocol holds out at ``seed``: group ``seed % folds`` of the sorted tasks
        dealt in the order of a permutation seeded with ``seed // folds``."""
        tasks = sorted(set(tasks))
        if len(tasks) < self.folds:
            raise ValueError(f"protocol {self.name!r}: the source holds {len(tasks)} task(s) ({', '.join(tasks)}), "
                             f"too few for {self.folds} folds")
        order = np.random.default_rng(seed // self.folds).permutation(len(tasks))
        return tuple(sorted(tasks[i] for i in order[seed % self.folds::self.folds]))

    def _unseen_task_split(self, source: RolloutSet, seed: int) -> Split:
        held_out = set(self.held_out_tasks([info.task for info in source.infos], seed))
        seen = source.filter(lambda info: info.task not in held_out)
        train, calibration = seen.split(self.fractions, seed=seed)
        return Split(train, calibration, source.filter(lambda info: info.task in held_out),
                     held_out_tasks=tuple(sorted(held_out)))

    def _check_embodiments(self, source: RolloutSet, target: RolloutSet) -> None:
        """A cross-embodiment test set must come from environments (robots) the source never ran."""
        shared = sorted({info.env for info in source.infos} & {info.env for info in target.infos})
        if shared:
            raise ValueError(f"protocol {self.name!r}: a cross-embodiment protocol's source and target share the "
                             f"environment(s) {shared}; put each robot's environments on one side only")

    def _side(self, rollouts: RolloutSet, filters: dict[str, Any], side: str) -> RolloutSet:
        selected = rollouts.filter(**filters)
        if len(selected) == 0:
            raise ValueError(f"protocol {self.name!r}: no episode matches the {side} filters {filters}")
        return selected


def _top_up(split: Split, wanted: int, seed: int) -> Split:
    """Move training successes to calibration until it holds ``wanted`` successes, or half the training ones moved."""
    missing = wanted - len(split.calibration.successes())
    train_successes = split.train.successes()
    movable = min(missing, len(train_successes) // 2)
    if movable <= 0:
        return split
    ids = sorted(train_successes.episode_ids)
    moved = set(ids[i] for i in np.random.default_rng(seed).permutation(len(ids))[:movable])
    train = split.train.filter(lambda info: info.episode_id not in moved)
    calibration = RolloutSet.concat(split.calibration, split.train.filter(lambda info: info.episode_id in moved))
    return dataclasses.replace(split, train=train, calibration=calibration, moved_to_calibration=movable)
