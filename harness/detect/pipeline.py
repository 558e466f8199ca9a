"""The shared detection pipeline: signals → z-normalisation → SignalGRUs (one per signal and/or a joint one) →
mean fusion.

Subclasses provide the signals (:meth:`SignalFusionDetector._signals`); the
pipeline does the rest, identically for Tri-Info and every signal-based
baseline, so comparisons differ only in the signals. Steps where a signal is
NaN (no opinion yet: before the first full window) stay NaN through scaling,
the GRUs and fusion, so the detector's score is NaN there: no alarm, no
pooling, no calibration, no loss. Calibration (conformal
thresholds) stays outside, in the harness; :meth:`calibrate` is the same
:class:`FunctionalCP` offered as a convenience, and also fits the mode
diagnoser on the calibration successes.
"""

from __future__ import annotations

import abc
import copy
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple, Self

import numpy as np

from harness.contracts import Capabilities, Detector, StepRecord
from harness.data import RolloutSet
from harness.detect.conformal import FunctionalCP
from harness.detect.diagnosis import Diagnosis, ModeDiagnoser, can_diagnose
from harness.detect.fusion import MeanFusion
from harness.detect.gru import SignalGRU, StackedGRUStepper, fit_independent, stratified_split
from harness.eval.metrics import auc_max_pooled
from harness.info import MetricScaler

#: The member that reads every signal at once (``fusion`` other than ``"late"``).
JOINT = "joint"
#: ``fusion`` choices: the paper's late fusion, both (the joint GRU a member of the mean), one joint GRU, or the
#: one of these three that a held-out part of the training rollouts prefers (:meth:`SignalFusionDetector.fit_grus`).
FUSIONS = ("late", "late+joint", "joint", "select")


class StepResult(NamedTuple):
    """What an online monitor reports after each step (a named tuple: immutable, and cheap to build in a
    control loop).

    ``p_fail`` is the fused mean probability of failure, ``score`` its
    z-normalised value (what :meth:`Detector.score` returns and the threshold
    applies to), ``threshold`` θ at this step's progress (NaN without
    calibration), ``alarm`` whether ``score > threshold`` now and ``alarmed``
    whether it has alarmed at any step so far. ``signals`` (the scaled, unclipped
    signal values), ``mode`` (the diagnosed failure mode) and ``drivers`` (the
    signals beyond the diagnosis threshold) are computed when read, so a
    control loop that only checks ``alarm`` does not pay for the diagnosis.
    """

    p_fail: float
    score: float
    threshold: float
    alarm: bool
    alarmed: bool
    names: tuple[str, ...]
    z: np.ndarray
    progress: float | None
    diagnoser: ModeDiagnoser | None

    def __repr__(self) -> str:
        return (f"StepResult(p_fail={self.p_fail!r}, score={self.score!r}, threshold={self.threshold!r}, "
                f"alarm={self.alarm!r}, alarmed={self.alarmed!r})")

    @property
    def signals(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.z)))

    def _diagnosis(self) -> Diagnosis | None:
        if self.diagnoser is None or self.progress is None:
            return None
        return self.diagnoser.mode_of(self.diagnoser.z_scores(self.z, self.progress))

    @property
    def mode(self) -> str:
        diagnosis = self._diagnosis()
        return "unknown" if diagnosis is None else diagnosis.mode

    @property
    def drivers(self) -> tuple[str, ...]:
        diagnosis = self._diagnosis()
        return () if diagnosis is None else diagnosis.drivers


class SignalFusionDetector(Detector):
    """Base of per-signal GRU detectors. Subclasses set ``requires`` and implement the signal hooks.

    GRU hyperparameters are the subclass's ``__init__`` keywords
    ``hidden_size``, ``epochs``, ``batch_size``, ``learning_rate``,
    ``weight_decay``, ``dropout``, ``validation_fraction`` and ``patience``
    (early stopping), ``min_updates``, ``truncation`` (steps per truncated
    backpropagation update), ``memory_horizon`` and ``input_init`` (the GRU's initialisation; see
    :class:`~harness.detect.gru.SignalGRU`); ``scaling`` and ``clip`` configure the
    :class:`~harness.info.MetricScaler`; ``fuse`` picks the members to fuse
    (default: those of ``fusion``), and can change after fitting with :meth:`with_fusion`.

    ``fusion`` (class default ``"late"``; Tri-Info's parameter, ``"select"`` by default) chooses the
    members whose mean P(failure) is the score: ``"late"``, one GRU per signal (the paper's fusion);
    ``"joint"``, one GRU reading every signal at once (:data:`JOINT`, with fan-in input weights, outside the
    paper); ``"late+joint"``, both; ``"select"``, the one of these three with the highest max-pooled AUC (the
    metric the benchmark ranks by) on a stratified ``selection_fraction`` of the training rollouts held out
    from the GRUs' training, refitted on all of them. Learned: ``fused_`` (the members, fused unless
    ``fuse`` names a subset), ``grus_`` (member name → GRU) and, under ``"select"``, ``selection_`` (each
    candidate's held-out AUC). Why a choice at all: the fusion that beats
    the running-summary floor depends on the source (``leaderboards/v1/floor-study``, "Late fusion against
    joint fitting", and "Choosing the fusion on held-out rollouts").
    """

    fusion: str = "late"
    selection_fraction: float = 0.25

    scaling: str
    clip: float | None
    patience: int
    min_updates: int
    truncation: int | None
    memory_horizon: int | None
    input_init: str
    hidden_size: int
    epochs: int
    batch_size: int
    learning_rate: float
    weight_decay: float
    dropout: float
    validation_fraction: float
    fuse: Sequence[str] | None
    diagnosis_threshold: float

    @property
    def capabilities(self) -> Capabilities:  # type: ignore[override]  # depends on the signals
        """Signals, streaming and persistence always; diagnosis where the mode rules read these signals."""
        return Capabilities(signals=True, diagnosis=can_diagnose(self.signal_names), streaming=True,
                            persistence=True)

    # -- signal hooks ---------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def signal_names(self) -> tuple[str, ...]:
        """The signals, in column order."""

    @abc.abstractmethod
    def _fit_signals(self, train: RolloutSet, seed: int) -> None:
        """Fit whatever the signals need (projections), on training rollouts only."""

    @abc.abstractmethod
    def _signals(self, rollouts: RolloutSet) -> list[np.ndarray]:
        """Raw signal arrays (T, m) per rollout; NaN marks unscored (warm-up) steps."""

    @abc.abstractmethod
    def _signal_stream(self, source: str | None) -> Any:
        """Per-step signal extractor for ``source`` (None: the only one): ``reset()``, ``update(record) -> (m,)``."""

    # -- pipeline -------------------------------------------------------------------------------
    def fit(self, train: RolloutSet, *, seed: int = 0) -> Self:
        self._check_rollouts(train)
        train = train.load()
        self._fit_signals(train, seed)
        self.scaler_ = MetricScaler(self.scaling, self.clip).fit(self._signals(train))
        return self.fit_grus(self.normalised_signals(train), train.labels(), seed=seed)

    def fit_grus(self, normalised: list[np.ndarray], labels: np.ndarray, *, seed: int = 0) -> Self:
        """Fit the GRUs and the fusion on already normalised training signals (``fusion``: which members).

        Under ``fusion="select"`` every member (one GRU per signal and the joint GRU) is first fitted on the
        training rollouts less a held-out ``selection_fraction`` (:func:`~harness.detect.gru.stratified_split`);
        the candidate fusion whose mean probability has the highest max-pooled AUC on the held-out rollouts
        (ties: the order of :data:`FUSIONS`) is chosen, and its members are refitted on all the training
        rollouts, as a fixed ``fusion`` would fit them. The AUC, not the held-out per-step log loss: over the
        floor study's splits the loss rule fell further below the floor where it chose wrong (v1 Diffusion
        ManiSkill, −0.07) than the AUC rule did (v1 ACT PyBullet, −0.02; ``leaderboards/v1/floor-study``,
        "Choosing the fusion on held-out rollouts"). The GRUs are independent and fit in parallel threads
        where torch may use several (:func:`~harness.detect.gru.fit_independent`); the models do not depend
        on it.

        :meth:`fit` ends here; on its own it lets a study of the GRU's training options (a copy of a fitted
        detector with other ``epochs`` or ``learning_rate``) reuse the signals instead of recomputing them.
        """
        check_fusion(self.fusion, self.selection_fraction)
        labels = np.asarray(labels)
        fusion = self.fusion
        if fusion == "select":
            kept, held = stratified_split(labels, self.selection_fraction, seed)
            self.grus_ = self._fit_members([normalised[i] for i in kept], labels[kept], seed,
                                           self.members_of("late+joint"))
            probabilities = self._probabilities([normalised[i] for i in held])
            self.selection_ = {candidate: auc_max_pooled(self._mean_of(probabilities, self.members_of(candidate)),
                                                         labels[held]) for candidate in FUSIONS[:-1]}
            fusion = max(FUSIONS[:-1], key=lambda candidate: self.selection_[candidate])
        self.grus_ = self._fit_members(normalised, labels, seed, self.members_of(fusion))
        self.fusion_ = MeanFusion().fit(self.fused_, self._probabilities(normalised))
        return self

    def members_of(self, fusion: str) -> tuple[str, ...]:
        """The members a ``fusion`` other than ``"select"`` fuses."""
        return {"late": self.signal_names, "joint": (JOINT,), "late+joint": (*self.signal_names, JOINT)}[fusion]

    @property
    def fused_(self) -> tuple[str, ...]:
        """The members the fit chose, in ``grus_`` order (only they are fitted)."""
        return tuple(self.grus_)

    @property
    def fused_members(self) -> tuple[str, ...]:
        """The members the score fuses: ``fuse`` where given, else the fitted ``fused_``."""
        return tuple(self.fuse) if self.fuse is not None else self.fused_

    def _fit_members(self, normalised: list[np.ndarray], labels: np.ndarray, seed: int,
                     members: tuple[str, ...]) -> dict[str, SignalGRU]:
        """The GRUs of ``members``, by name: a signal's reads its column (seed ``seed + q`` for signal ``q``), the
        joint GRU every column (fan-in input weights, seed ``seed``)."""
        grus, inputs, seeds = [], [], []
        for member in members:
            columns = list(self._member_inputs(member))
            params = SignalGRU.like(self).get_params()
            grus.append(SignalGRU(**{**params, "input_init": "fan_in"}) if member == JOINT else SignalGRU(**params))
            inputs.append([z[:, columns] for z in normalised])
            seeds.append(seed if member == JOINT else seed + columns[0])
        return dict(zip(members, fit_independent(grus, inputs, labels, seeds)))

    def fusion_notes(self) -> dict[str, str]:
        """What the last fit fuses, for :meth:`~harness.contracts.Detector.fit_notes` (none under the default
        late fusion): the members and, under ``"select"``, each candidate's held-out AUC."""
        if not hasattr(self, "fused_") or self.fusion == "late":
            return {}
        note = " + ".join(self.fused_)
        if hasattr(self, "selection_"):
            note += " (held-out AUC " + ", ".join(f"{c} {auc:.3f}" for c, auc in self.selection_.items()) + ")"
        return {"fusion": note}

    def _member_inputs(self, member: str) -> tuple[int, ...]:
        """The signal columns ``member`` reads."""
        return tuple(range(len(self.signal_names))) if member == JOINT else (self.signal_names.index(member),)

    def _mean_of(self, probabilities: list[np.ndarray], members: tuple[str, ...]) -> list[np.ndarray]:
        """The mean P(failure) of ``members`` from per-member ``probabilities`` (columns in ``grus_`` order)."""
        columns = [list(self.grus_).index(member) for member in members]
        return [p[:, columns].mean(axis=1) for p in probabilities]

    def normalised_signals(self, rollouts: RolloutSet, *, clipped: bool = True) -> list[np.ndarray]:
        """Signals scaled with training statistics (unscored steps stay NaN): what the GRUs read (``clipped``),
        or unclipped, what the mode diagnosis reads."""
        return [self.scaler_.transform(values, clipped=clipped) for values in self._signals(rollouts)]

    def _probabilities(self, normalised: list[np.ndarray]) -> list[np.ndarray]:
        per_member = [gru.predict_proba([z[:, list(self._member_inputs(name))] for z in normalised])
                      for name, gru in self.grus_.items()]
        return [np.stack(columns, axis=1) for columns in zip(*per_member)]

    def probabilities(self, rollouts: RolloutSet) -> list[np.ndarray]:
        """Each fused member's P(failure), (T, members) per rollout, columns in ``grus_`` order (``fused_``)."""
        self._check_fitted()
        self._check_rollouts(rollouts)
        return self._probabilities(self.normalised_signals(rollouts))

    def score(self, rollouts: RolloutSet) -> list[np.ndarray]:
        return [self.fusion_.fuse(p, self.fused_members)[1] for p in self.probabilities(rollouts)]

    def with_fusion(self, signals: Sequence[str]) -> Self:
        """The same fitted detector fusing only ``signals`` (member names: signals, or :data:`JOINT` where it
        was fitted; no retraining)."""
        self._check_fitted()
        view = copy.copy(self)
        view.fuse = tuple(signals)
        self.fusion_.statistics(view.fuse)  # validates the names
        return view

    # -- calibration and diagnosis --------------------------------------------------------------
    def calibrate(self, calibration: RolloutSet, *, alpha: float = 0.1, method: str = "band") -> Self:
        """Fit the conformal threshold and the mode diagnoser on the calibration set's successes."""
        self._check_fitted()
        successes = calibration.successes().load()
        self.cp_ = FunctionalCP(alpha=alpha, method=method).fit(self.score(successes))
        self.diagnoser_ = ModeDiagnoser(threshold=self.diagnosis_threshold).fit(
            self.signal_names, self.normalised_signals(successes, clipped=False))
        return self

    def diagnose(self, rollouts: RolloutSet) -> list[Diagnosis]:
        """Each rollout's failure mode, from the signals around its first alarm."""
        if not hasattr(self, "diagnoser_"):
            raise ValueError("call calibrate(calibration rollouts) before diagnose()")
        scores = self.score(rollouts)
        return [self.diagnoser_.diagnose_rollout(values, curve, self.cp_.alarm_step(curve))
                for values, curve in zip(self.normalised_signals(rollouts, clipped=False), scores)]

    # -- persistence (see harness.detect.persistence) --------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """The fitted state as plain containers and tensors (declared ``persistence``)."""
        state: dict[str, Any] = {"scaler": self.scaler_.to_state(), "fusion": self.fusion_.to_state(),
                                 "grus": {name: gru.state_dict() for name, gru in self.grus_.items()},
                                 "signals": self._signal_state()}
        if hasattr(self, "selection_"):
            state["selection"] = dict(self.selection_)
        if hasattr(self, "cp_"):
            state["cp"] = self.cp_.to_state()
            state["diagnoser"] = self.diagnoser_.to_state()
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`'s output on an unfitted detector of the same parameters."""
        self._load_signal_state(state["signals"])
        self.scaler_ = MetricScaler.from_state(state["scaler"])
        self.fusion_ = MeanFusion.from_state(state["fusion"])
        self.grus_ = {name: SignalGRU.from_state_dict(gru) for name, gru in state["grus"].items()}
        if "selection" in state:
            self.selection_ = dict(state["selection"])
        if "cp" in state:
            self.cp_ = FunctionalCP.from_state(state["cp"])
            self.diagnoser_ = ModeDiagnoser.from_state(state["diagnoser"])

    @abc.abstractmethod
    def _signal_state(self) -> dict[str, Any]:
        """The fitted state of the signal extraction."""

    @abc.abstractmethod
    def _load_signal_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`_signal_state`."""

    # -- online use -----------------------------------------------------------------------------
    def monitor(self, *, source: str | None = None, horizon: int | None = None) -> SignalMonitor:
        """A streaming monitor for one source; ``horizon`` (expected episode length) maps steps to progress for θ.

        ``source`` is a source fingerprint or a policy name that identifies one source the detector was
        trained on (None when it knows only one). Its score is NaN until the signals can speak.
        """
        self._check_fitted()
        return SignalMonitor(self, self._signal_stream(source), horizon)


class SignalMonitor:
    """Online counterpart of :meth:`SignalFusionDetector.score`: the same numbers, one step at a time.

    Everything a step needs that does not depend on the step is prepared here, once: the fused members (only
    they are stepped) and,
    with a horizon, θ and its alarm bound at every step. A step is then the signal stream, one compiled call
    for the scaling, the GRUs and the fusion, and two lookups.
    """

    def __init__(self, detector: SignalFusionDetector, stream: Any, horizon: int | None) -> None:
        self._names = detector.signal_names
        self._stream = stream
        members = detector.fused_members
        self._grus = StackedGRUStepper([detector.grus_[name] for name in members],
                                       [detector._member_inputs(name) for name in members])
        self._mean, self._std = detector.fusion_.statistics(members)
        self._members = np.arange(len(members), dtype=np.int64)
        scaler = detector.scaler_
        self._center, self._scale = scaler.center_, scaler.scale_
        self._clip = np.inf if scaler.clip is None else float(scaler.clip)
        self._diagnoser: ModeDiagnoser | None = getattr(detector, "diagnoser_", None)
        self.horizon = horizon
        cp: FunctionalCP | None = getattr(detector, "cp_", None)
        # Python lists of floats: a step indexes them and compares plain floats, with no NumPy scalars.
        self._progress: list[float] | None = None
        self._thresholds: list[float] | None = None
        self._bounds: list[float] | None = None
        if horizon and horizon > 1:
            progress = np.minimum(np.arange(horizon) / (horizon - 1), 1.0)
            self._progress = progress.tolist()
            if cp is not None:
                self._thresholds, self._bounds = cp.threshold(progress).tolist(), cp.alarm_bound(progress).tolist()
        self.reset()

    def reset(self) -> None:
        self._stream.reset()
        self._grus.reset()
        self._t = 0
        self._alarmed = False

    def step(self, state_emb: np.ndarray, action_emb: np.ndarray, **extra: np.ndarray) -> StepResult:
        """Consume one step's embeddings (plus any other state fields the projection uses) and report."""
        return self._advance(StepRecord(action=np.empty(0), state_emb=state_emb, action_emb=action_emb), extra)

    def update(self, record: StepRecord) -> float:
        """The :class:`~harness.contracts.Monitor` contract: the fused score for one step."""
        return self._advance(record, {}).score

    def _advance(self, record: StepRecord, extra: dict[str, np.ndarray]) -> StepResult:
        z = np.empty(len(self._names))
        p_fail = self._grus.step_scaled(self._stream.update(record, extra), self._center, self._scale, self._clip,
                                        self._members, z)
        score = (p_fail - self._mean) / self._std
        progress = None
        threshold = math.nan
        alarm = False
        if self._progress is not None:
            at = min(self._t, len(self._progress) - 1)
            progress = self._progress[at]
            if self._bounds is not None:
                threshold = self._thresholds[at]
                alarm = score > self._bounds[at]
        self._alarmed |= alarm
        self._t += 1
        return StepResult(p_fail, score, threshold, alarm, self._alarmed, self._names, z, progress, self._diagnoser)


def resolve_source(requested: str | None, names: Mapping[str, str]) -> str:
    """The source a monitor serves, from ``names`` (source fingerprint → policy name) of the trained sources.

    ``requested`` is a fingerprint, a policy name that names exactly one trained source, or None when the
    detector knows only one source.
    """
    known = sorted(names)
    if requested in names:
        return requested
    candidates = known if requested is None else [source for source in known if names[source] == requested]
    if len(candidates) == 1:
        return candidates[0]
    if requested is None:
        raise ValueError(f"this detector was trained on several sources {known}; name one")
    if not candidates:
        raise ValueError(f"this detector has no signals fitted for {requested!r} (it knows {known}); fit it on "
                         f"rollouts that include {requested!r}")
    raise ValueError(f"policy {requested!r} names several sources {candidates}; pass one of these fingerprints")


def check_fusion(fusion: str, selection_fraction: float) -> None:
    """Raise a clear error for a ``fusion`` not in :data:`FUSIONS` or a held-out fraction outside (0, 1)."""
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
    if fusion == "select" and not 0 < selection_fraction < 1:
        raise ValueError(f"selection_fraction must lie in (0, 1) to hold rollouts out, got {selection_fraction}")
