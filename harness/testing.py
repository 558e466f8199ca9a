"""Conformance checks for detector plugins, the counterpart of scikit-learn's ``check_estimator``.

Plugin authors call it in their own tests::

    from harness.testing import check_detector

    def test_my_detector_conforms():
        check_detector(MyDetector)          # a class, an instance or a registered id

Each check raises ``AssertionError`` with a message naming the check.

The "no opinion" rule: a score may be NaN at steps the detector cannot score
yet (see :mod:`harness.contracts`); the checks compare NaN positions as well
as values, reject ±Inf, and require a scored step on every test episode at
least as long as the shortest training episode.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from harness.contracts import Capabilities, Detector, capabilities_of, step_records
from harness.data import OPTIONAL_STEP_FIELDS, STEP_FIELDS, MissingFieldError, RolloutSet
from harness.data.synthetic import make_synthetic_rollouts
from harness.errors import MonitorUnavailableError, NotFittedError

#: Tolerance for "the same numbers": single-episode against batch scores, monitor against batch scores.
_TOLERANCE = {"rtol": 1e-5, "atol": 1e-6}


def check_detector(detector: str | type[Detector] | Detector, *, seed: int = 0) -> list[str]:
    """Run every conformance check on ``detector`` and return the names of the checks passed.

    ``detector`` is a registered id, a :class:`Detector` subclass (built with
    its defaults) or an instance (cloned, so it is left untouched). The data
    are small synthetic RolloutSets with every optional field present and
    episode lengths from 6 to 70 steps. Besides the checks every detector
    runs, each capability it declares (:class:`~harness.contracts.Capabilities`)
    is tested, and a method it defines without declaring it fails.
    """
    prototype = _instantiate(detector)
    train = make_synthetic_rollouts(24, seed=seed, length=(30, 70), id_prefix="train")
    test = make_synthetic_rollouts(8, seed=seed + 1, length=(6, 70), id_prefix="test")
    capabilities = capabilities_of(prototype)
    checks: list[Callable[[Detector, RolloutSet, RolloutSet, int], None]] = [
        check_requires_declared,
        check_capabilities_declared,
        check_params_round_trip,
        check_score_before_fit_raises,
        check_fit_returns_self_and_keeps_params,
        check_score_shapes_and_finite,
        check_deterministic_under_seed,
        check_scores_independent_of_batch,
        check_missing_field_errors,
    ]
    checks += [check for capability, check in CAPABILITY_CHECKS if getattr(capabilities, capability)]
    if capabilities.fit_outcomes == "successes":
        checks.append(check_fits_on_successes_only)
    for check in checks:
        check(prototype, train, test, seed)
    return [check.__name__ for check in checks]


def _instantiate(detector: str | type[Detector] | Detector) -> Detector:
    if isinstance(detector, str):
        from harness import make_detector

        detector = make_detector(detector)
    elif inspect.isclass(detector):
        detector = detector()
    if not isinstance(detector, Detector):
        raise TypeError(f"check_detector needs a harness.contracts.Detector, got {type(detector).__name__}")
    return detector


def _fail(check: str, message: str) -> AssertionError:
    return AssertionError(f"check_detector[{check}]: {message}")


def check_requires_declared(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """``requires`` is a tuple of known rollout field names."""
    requires = type(prototype).requires
    if not isinstance(requires, tuple) or not requires:
        raise _fail("requires", f"{type(prototype).__name__}.requires must be a non-empty tuple of field names, "
                                f"got {requires!r}")
    unknown = [name for name in requires if name not in STEP_FIELDS]
    if unknown:
        raise _fail("requires", f"unknown field(s) {unknown}; rollout fields are {list(STEP_FIELDS)}")


def check_params_round_trip(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Every ``__init__`` parameter is stored under its own name and survives ``clone``."""
    try:
        params = prototype.get_params()
    except AttributeError as error:
        raise _fail("params", f"an __init__ parameter is not stored as an attribute of the same name: {error}")
    cloned = prototype.clone().get_params()
    if _repr_params(cloned) != _repr_params(params):
        raise _fail("params", f"clone() changed the parameters: {params} -> {cloned}")
    if prototype.clone().is_fitted():
        raise _fail("params", "a new detector already has learned attributes (names ending in '_'); "
                              "__init__ must only store parameters")


def check_score_before_fit_raises(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """``score`` on an unfitted detector raises :class:`NotFittedError`."""
    try:
        prototype.clone().score(test)
    except NotFittedError:
        return
    except Exception as error:
        raise _fail("not-fitted", f"score() before fit() raised {type(error).__name__}, expected NotFittedError")
    raise _fail("not-fitted", "score() before fit() did not raise NotFittedError")


def check_fit_returns_self_and_keeps_params(prototype: Detector, train: RolloutSet, test: RolloutSet,
                                            seed: int) -> None:
    """``fit`` returns the detector itself and leaves its parameters unchanged."""
    detector = prototype.clone()
    before = _repr_params(detector.get_params())
    returned = detector.fit(train, seed=seed)
    if returned is not detector:
        raise _fail("fit", "fit() must return self")
    if _repr_params(detector.get_params()) != before:
        raise _fail("fit", "fit() changed constructor parameters; store learned state in attributes ending in '_'")
    if not detector.is_fitted():
        raise _fail("fit", "fit() set no learned attribute (a public name ending in '_')")


def check_score_shapes_and_finite(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """``score`` returns one float array of length T per rollout: finite, or NaN where it has no opinion yet.

    NaN everywhere is no detector: every test episode at least as long as the shortest training episode
    must have a scored step.
    """
    scores = prototype.clone().fit(train, seed=seed).score(test)
    _check_score_list(scores, test, "scores")
    shortest = int(train.lengths().min())
    for rollout_scores, info in zip(scores, test.infos):
        if info.length >= shortest and not np.isfinite(rollout_scores).any():
            raise _fail("scores", f"episode {info.episode_id!r} ({info.length} steps, as long as training episodes)"
                                  " has no scored step: every score is NaN")


def _check_score_list(scores: Any, rollouts: RolloutSet, check: str) -> None:
    if not isinstance(scores, list) or len(scores) != len(rollouts):
        raise _fail(check, f"score() must return a list with one array per rollout ({len(rollouts)}), "
                           f"got {type(scores).__name__} of length {len(scores) if hasattr(scores, '__len__') else '?'}")
    for rollout_scores, info in zip(scores, rollouts.infos):
        array = np.asarray(rollout_scores)
        if array.shape != (info.length,):
            raise _fail(check, f"episode {info.episode_id!r}: scores have shape {array.shape}, "
                               f"expected ({info.length},)")
        if not np.issubdtype(array.dtype, np.floating) or np.isinf(array).any():
            raise _fail(check, f"episode {info.episode_id!r}: scores must be floats, finite or NaN (no opinion "
                               f"yet); ±Inf is not allowed")


def check_deterministic_under_seed(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Two detectors fitted with the same seed give identical scores."""
    first = prototype.clone().fit(train, seed=seed).score(test)
    second = prototype.clone().fit(train, seed=seed).score(test)
    for a, b, info in zip(first, second, test.infos):
        if not np.array_equal(a, b, equal_nan=True):
            raise _fail("determinism", f"episode {info.episode_id!r}: scores differ between two fits with "
                                       f"seed={seed} (max difference {np.max(np.abs(a - b)):.3g})")


def check_scores_independent_of_batch(prototype: Detector, train: RolloutSet, test: RolloutSet,
                                      seed: int) -> None:
    """An episode's scores do not depend on which other episodes are scored with it."""
    detector = prototype.clone().fit(train, seed=seed)
    together = detector.score(test)
    for index, info in enumerate(test.infos):
        alone = detector.score(test[index:index + 1])[0]
        if not np.allclose(alone, together[index], equal_nan=True, **_TOLERANCE):
            raise _fail("batch-independence", f"episode {info.episode_id!r}: scores (or their NaN steps) change "
                                              "when it is scored alone rather than with other episodes")


def check_missing_field_errors(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """``fit`` and ``score`` reject a set lacking a required optional field with :class:`MissingFieldError`."""
    fitted = prototype.clone().fit(train, seed=seed)
    for field_name in (name for name in type(prototype).requires if name in OPTIONAL_STEP_FIELDS):
        stripped_train = RolloutSet(r.replace(**{field_name: None}) for r in train)
        stripped_test = RolloutSet(r.replace(**{field_name: None}) for r in test)
        for stage, call in (("fit", lambda: prototype.clone().fit(stripped_train, seed=seed)),
                            ("score", lambda: fitted.score(stripped_test))):
            try:
                call()
            except MissingFieldError as error:
                if field_name not in str(error):
                    raise _fail("missing-field", f"{stage}() error does not name the field {field_name!r}: "
                                                 f"{error}")
                continue
            except Exception as error:
                raise _fail("missing-field", f"{stage}() without {field_name!r} raised {type(error).__name__}: "
                                             f"{error}; expected MissingFieldError (call self._check_rollouts)")
            raise _fail("missing-field", f"{stage}() accepted rollouts without the required field {field_name!r}")


#: The methods each capability stands for: a detector defines them if and only if it declares the capability.
CAPABILITY_METHODS: dict[str, tuple[str, ...]] = {
    "signals": ("signal_names", "normalised_signals"), "diagnosis": ("calibrate", "diagnose"),
    "streaming": ("monitor",), "persistence": ("get_state", "set_state"),
    "native_calibration": ("calibrate_native", "native_alarm_steps"),
}


def _defines(detector: Detector, name: str) -> bool:
    """Whether the detector's class has ``name`` (for ``monitor``: overrides the base, which only refuses)."""
    if name == "monitor":
        return type(detector).monitor is not Detector.monitor
    return hasattr(type(detector), name)


def check_capabilities_declared(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """``capabilities`` is a :class:`~harness.contracts.Capabilities` and every declared capability's methods
    are defined. A capability's methods defined without declaring it warn (the harness reads the declaration
    only, so they go unused), unless ``capabilities`` is a property: a class whose capabilities depend on its
    parameters decides per instance."""
    declared = getattr(prototype, "capabilities", None)
    if not isinstance(declared, Capabilities):
        raise _fail("capabilities", f"{type(prototype).__name__}.capabilities must be a harness.contracts."
                                    f"Capabilities, got {type(declared).__name__}")
    decided_per_instance = isinstance(inspect.getattr_static(type(prototype), "capabilities"), property)
    for capability, methods in CAPABILITY_METHODS.items():
        defined = [name for name in methods if _defines(prototype, name)]
        if getattr(declared, capability) and len(defined) < len(methods):
            raise _fail("capabilities", f"declares {capability} but does not define "
                                        f"{sorted(set(methods) - set(defined))}")
        if not getattr(declared, capability) and defined and not decided_per_instance:
            warnings.warn(f"{type(prototype).__name__} defines {defined} but does not declare "
                          f"Capabilities({capability}=True): the harness will not use them", stacklevel=3)


def check_signals(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``signals``: ``signal_names`` is a tuple of str and ``normalised_signals`` gives one (T, m)
    float array per rollout, m = the number of names."""
    detector = prototype.clone().fit(train, seed=seed)
    names = detector.signal_names
    if not isinstance(names, tuple) or not names or not all(isinstance(name, str) for name in names):
        raise _fail("signals", f"signal_names must be a non-empty tuple of str, got {names!r}")
    signals = detector.normalised_signals(test)
    if not isinstance(signals, list) or len(signals) != len(test):
        raise _fail("signals", f"normalised_signals() must return a list with one array per rollout ({len(test)})")
    for values, info in zip(signals, test.infos):
        if np.asarray(values).shape != (info.length, len(names)):
            raise _fail("signals", f"episode {info.episode_id!r}: normalised_signals() has shape "
                                   f"{np.asarray(values).shape}, expected ({info.length}, {len(names)})")


def check_diagnosis(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``diagnosis``: ``calibrate`` returns self and ``diagnose`` names one known mode per rollout."""
    from harness.detect.diagnosis import MODES

    detector = prototype.clone().fit(train, seed=seed)
    if detector.calibrate(train, alpha=0.2) is not detector:
        raise _fail("diagnosis", "calibrate() must return self")
    diagnoses = detector.diagnose(test)
    if not isinstance(diagnoses, list) or len(diagnoses) != len(test):
        raise _fail("diagnosis", f"diagnose() must return a list with one Diagnosis per rollout ({len(test)})")
    unknown = sorted({getattr(d, "mode", repr(d)) for d in diagnoses} - set(MODES))
    if unknown:
        raise _fail("diagnosis", f"diagnose() named modes {unknown}; the report knows {list(MODES)}")


def check_monitor_matches_score(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``streaming``: ``monitor(source=None)`` streams one episode to the batch scores."""
    detector = prototype.clone().fit(train, seed=seed)
    try:
        monitor = detector.monitor(source=None)
    except (MonitorUnavailableError, TypeError) as error:
        raise _fail("monitor", f"declares streaming, but monitor(source=None) raised {type(error).__name__}: "
                               f"{error}")
    batch = detector.score(test)
    for rollout, expected in zip(test, batch):
        monitor.reset()
        streamed = np.array([monitor.update(record) for record in step_records(rollout)])
        if not np.array_equal(np.isnan(streamed), np.isnan(expected)):
            steps = np.flatnonzero(np.isnan(streamed) != np.isnan(expected))[:5]
            raise _fail("monitor", f"episode {rollout.episode_id!r}: monitor.update() is NaN (no opinion) at other "
                                   f"steps than score(): {steps}")
        if not np.allclose(streamed, expected, equal_nan=True, **_TOLERANCE):
            raise _fail("monitor", f"episode {rollout.episode_id!r}: monitor.update() scores differ from score() "
                                   f"(max difference {np.nanmax(np.abs(streamed - expected)):.3g})")


def check_persistence(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``persistence``: saved and loaded back, the detector gives the same scores."""
    import tempfile

    from harness.detect.persistence import load_detector, save_detector

    detector = prototype.clone().fit(train, seed=seed)
    with tempfile.TemporaryDirectory() as folder:
        loaded = load_detector(save_detector(detector, f"{folder}/detector"))
    for before, after, info in zip(detector.score(test), loaded.score(test), test.infos):
        if not np.allclose(before, after, equal_nan=True, **_TOLERANCE):
            raise _fail("persistence", f"episode {info.episode_id!r}: scores differ after save and load; "
                                       f"get_state() must hold every learned attribute")


def check_native_calibration(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``native_calibration``: after ``calibrate_native``, ``native_alarm_steps`` gives each rollout
    its first alarm step (an int inside the episode) or None."""
    detector = prototype.clone().fit(train, seed=seed)
    detector.calibrate_native(train, alpha=0.2)
    steps = detector.native_alarm_steps(test)
    if not isinstance(steps, list) or len(steps) != len(test):
        raise _fail("native", f"native_alarm_steps() must return a list with one entry per rollout ({len(test)})")
    for step, info in zip(steps, test.infos):
        if step is not None and not (isinstance(step, (int, np.integer)) and 0 <= step < info.length):
            raise _fail("native", f"episode {info.episode_id!r}: alarm step {step!r} is neither None nor a step "
                                  f"of the episode (0..{info.length - 1})")


def check_fits_on_successes_only(prototype: Detector, train: RolloutSet, test: RolloutSet, seed: int) -> None:
    """Declared ``fit_outcomes="successes"``: ``fit`` works on a training set of successes alone."""
    try:
        prototype.clone().fit(train.successes(), seed=seed)
    except Exception as error:
        raise _fail("fit-outcomes", f"declares fit_outcomes='successes', but fit() on successes alone raised "
                                    f"{type(error).__name__}: {error}")


#: The check of each capability, run when the detector declares it.
CAPABILITY_CHECKS: tuple[tuple[str, Callable[[Detector, RolloutSet, RolloutSet, int], None]], ...] = (
    ("signals", check_signals), ("diagnosis", check_diagnosis), ("streaming", check_monitor_matches_score),
    ("persistence", check_persistence), ("native_calibration", check_native_calibration),
)


def _repr_params(params: dict[str, Any]) -> str:
    return repr(sorted(params.items()))
