"""The baseline detector plugins: conformance, detection on their own signal, chance without it, n/a paths, native rules."""

from __future__ import annotations

import numpy as np
import pytest

from harness import make_detector
from harness.contracts import NativelyCalibrated
from harness.data import MissingFieldError, NotApplicableError, RolloutSet
from harness.data.synthetic import make_synthetic_rollouts
from harness.eval.metrics import auc_max_pooled
from harness.testing import check_detector
from tests.baseline_cases import make_case

GRU = {"hidden_size": 32, "epochs": 15}
#: id -> (small parameters, effects its signal sees, effects it must not react to)
CASES = {
    "safe-mlp": ({"epochs": 30}, ("latent",), ()),
    "safe-lstm": ({"epochs": 30, "hidden_size": 64}, ("latent",), ()),
    "stac": ({}, ("inconsistent",), ("wide",)),
    "stac-single": ({}, ("inconsistent",), ()),
    "gru-stac": (GRU, ("inconsistent",), ("wide",)),
    "fiper-ace": (GRU, ("spread",), ()),
    "fiper": ({"epochs": 10}, ("state", "spread"), ()),
    "fail-detect": ({"epochs": 10}, ("state",), ()),
    "fail-detect-rnd": ({"epochs": 10}, ("state",), ()),
    "var": (GRU, ("actions",), ()),
    "knn": (GRU, ("actions",), ()),
    "cos": (GRU, ("actions",), ()),
    "grad": (GRU, ("actions",), ()),
    "oracle": (GRU, ("privileged",), ("state", "actions")),
    "action-reversal": ({}, ("oscillate",), ("state", "actions")),
    "action-jerk": ({}, ("oscillate",), ("state", "actions")),
    "action-stall": ({}, ("freeze",), ("state", "oscillate")),
}
CONFORMANCE = {name: {**params, "epochs": 3} if "epochs" in params else params for name, (params, _, _) in CASES.items()}


GRU_PIPELINE = {"signals", "streaming", "persistence"}
#: What each baseline declares (harness.contracts.Capabilities) and what its fit needs.
DECLARED = {"safe-mlp": ({"streaming"}, "both"), "safe-lstm": ({"streaming"}, "both"),
            "stac": ({"streaming", "native_calibration"}, "any"),
            "stac-single": ({"streaming", "native_calibration"}, "any"),
            "gru-stac": (GRU_PIPELINE, "both"), "fiper-ace": (GRU_PIPELINE, "both"),
            "fiper": ({"native_calibration"}, "successes"), "fail-detect": ({"streaming"}, "successes"),
            "fail-detect-rnd": ({"streaming"}, "successes"), "oracle": ({"persistence"}, "both"),
            **{f"action-{kind}": ({"streaming", "persistence"}, "successes") for kind in ("reversal", "jerk", "stall")},
            **{name: (GRU_PIPELINE, "both") for name in ("var", "knn", "cos", "grad")}}


@pytest.mark.parametrize("name", sorted(CASES))
def test_baseline_declares_its_capabilities_and_passes_check_detector(name):
    detector = make_detector(name, **CONFORMANCE[name])
    offered, outcomes = DECLARED[name]
    assert set(detector.capabilities.offered()) == offered and detector.capabilities.fit_outcomes == outcomes
    passed = check_detector(detector)  # the 9 checks of every detector, and one per declared capability
    assert len(passed) == 9 + len(offered) + (outcomes == "successes")


def _auc(name: str, effects: tuple[str, ...]) -> float:
    params = CASES[name][0]
    detector = make_detector(name, **params).fit(make_case(effects, seed=0), seed=0)
    test = make_case(effects, seed=1)
    return auc_max_pooled(detector.score(test), test.labels())


@pytest.mark.parametrize("name", sorted(CASES))
def test_baseline_detects_failures_in_its_own_signal(name):
    assert _auc(name, CASES[name][1]) >= 0.75


@pytest.mark.parametrize("name", sorted(CASES))
def test_baseline_is_near_chance_without_its_signal(name):
    assert 0.3 <= _auc(name, CASES[name][2]) <= 0.7


def test_chance_is_at_chance_whatever_the_failures_show_and_fixed_per_episode():
    every_effect = make_case(("actions", "state", "latent", "spread", "privileged"), seed=1, n=200)
    detector = make_detector("chance")
    assert detector.capabilities.offered() == ["persistence"] and detector.capabilities.fit_outcomes == "any"
    assert len(check_detector(detector)) == 9 + 1
    scores = detector.fit(make_case(seed=0).successes(), seed=3).score(every_effect)
    assert 0.4 <= auc_max_pooled(scores, every_effect.labels()) <= 0.6
    alone = detector.score(RolloutSet(list(every_effect)[5:6]))[0]
    assert np.array_equal(alone, scores[5]) and ((0 <= alone) & (alone < 1)).all()
    assert not np.array_equal(make_detector("chance").fit(every_effect, seed=4).score(every_effect)[5], alone)


def test_the_oracle_is_bound_to_its_state_dimensions():
    oracle = make_detector("oracle", **CONFORMANCE["oracle"]).fit(make_case(seed=0), seed=0)
    narrower = _without(make_case(seed=1), obs_state=np.zeros((60, 4)))
    with pytest.raises(NotApplicableError, match="obs_state dims 6 vs 4"):
        oracle.score(narrower)


# -- n/a paths ------------------------------------------------------------------------------------

def _without(rollouts: RolloutSet, **changes) -> RolloutSet:
    return RolloutSet(r.replace(**changes) for r in rollouts)


@pytest.mark.parametrize("name", ["stac", "stac-single", "gru-stac", "fiper-ace", "fiper"])
def test_chunk_detectors_without_samples_say_how_to_collect_them(name):
    rollouts = _without(make_case(n=6), sampled_chunks=None)
    with pytest.raises(MissingFieldError, match=r"sampled_chunks.*--option samples=N") as caught:
        make_detector(name).fit(rollouts)
    assert isinstance(caught.value, NotApplicableError)


def test_the_collect_hint_names_real_flags_and_a_real_option():
    """The fix an n/a reason gives must work: `failbench collect` has its flags, lerobot-diffusion its option."""
    import inspect
    import re

    import typer

    from harness.cli import app
    from harness.info.chunks import GENERATIVE_HINT
    from plugins.policies.lerobot_policy import DiffusionPolicyAdapter

    collect = typer.main.get_command(app).commands["collect"]
    flags = {flag for param in collect.params for flag in param.opts}
    assert set(re.findall(r"--[a-z-]+", GENERATIVE_HINT)) <= flags
    options = re.findall(r"--option (\w+)=", GENERATIVE_HINT)
    assert options and set(options) <= set(inspect.signature(DiffusionPolicyAdapter).parameters)


@pytest.mark.parametrize("name", ["stac", "gru-stac", "fiper-ace", "fiper"])
def test_sampling_detectors_refuse_a_deterministic_policy(name):
    rollouts = make_case(n=6, n_samples=1)
    with pytest.raises(NotApplicableError, match=r"n/a: .*at least 2 sampled chunks per call, these rollouts have 1"):
        make_detector(name).fit(rollouts)


def test_stac_single_runs_on_a_deterministic_policys_executed_chunk():
    rollouts = make_case(n=6, n_samples=1)
    scores = make_detector("stac-single").fit(rollouts).score(rollouts)
    assert all(np.isfinite(s).all() for s in scores)


def test_stac_refuses_chunks_that_do_not_overlap():
    rollouts = make_case(n=4, horizon=2, exec_horizon=2)
    with pytest.raises(NotApplicableError, match="do not overlap"):
        make_detector("stac").fit(rollouts)


@pytest.mark.parametrize("name, field", [("safe-mlp", "latent"), ("fail-detect", "state_emb"),
                                         ("fail-detect-rnd", "state_emb"), ("fiper", "state_emb")])
def test_embedding_detectors_refuse_other_dimensions(name, field):
    detector = make_detector(name, epochs=1).fit(make_case(n=8, emb_dim=8))
    other = make_case(n=4, emb_dim=5, seed=3, policy="other")
    with pytest.raises(NotApplicableError, match=rf"n/a: {field} dims 8 vs 5"):
        detector.score(other)


def test_safe_without_latent_names_the_field_and_the_fix():
    with pytest.raises(MissingFieldError, match=r"latent.*policy adapter that records it"):
        make_detector("safe-mlp").fit(_without(make_case(n=4), latent=None))


# -- native rules ---------------------------------------------------------------------------------

def test_stac_native_rule_is_the_quantile_of_success_maxima():
    train, calibration = make_case(("inconsistent",), n=20, seed=0), make_case(("inconsistent",), n=40, seed=1)
    detector = make_detector("stac").fit(train)
    assert isinstance(detector, NativelyCalibrated)
    detector.calibrate_native(calibration, alpha=0.05)
    maxima = [s.max() for s in detector.score(calibration.successes())]
    assert detector.native_rule_.threshold_ == pytest.approx(np.quantile(maxima, 0.95))
    steps = detector.native_alarm_steps(calibration)
    for step, curve in zip(steps, detector.score(calibration)):
        expected = np.flatnonzero(curve >= detector.native_rule_.threshold_)
        assert step == (int(expected[0]) if len(expected) else None)
    labels = calibration.labels()
    assert np.mean([steps[i] is not None for i in np.flatnonzero(labels == 1)]) >= 0.9


def test_fiper_native_rule_needs_both_indicators():
    calibration = make_case(n=40, seed=1)
    detector = make_detector("fiper", epochs=5).fit(make_case(n=40, seed=0)).calibrate_native(calibration, alpha=0.1)
    novel_only, uncertain_only, both = (make_case(effects, n=20, seed=2) for effects in
                                        [("state",), ("spread",), ("state", "spread")])

    def alarm_rate(rollouts: RolloutSet) -> float:
        steps = detector.native_alarm_steps(rollouts)
        return float(np.mean([steps[i] is not None for i in np.flatnonzero(rollouts.labels() == 1)]))

    assert alarm_rate(both) >= 0.9
    assert alarm_rate(novel_only) <= 0.3 and alarm_rate(uncertain_only) <= 0.3


def test_monitors_refuse_a_policy_they_were_not_fitted_on():
    train = make_synthetic_rollouts(12, seed=0, policy="a", length=(30, 30), n_samples=8, chunk_horizon=8,
                                    exec_horizon=4)
    for name in ("stac", "var"):
        detector = make_detector(name, **({} if name == "stac" else {"hidden_size": 8, "epochs": 1})).fit(train)
        with pytest.raises(ValueError, match="no signals fitted for 'b'"):
            detector.monitor(source="b")
        assert detector.monitor(source="a") is not None
        assert detector.monitor(source=train.infos[0].source) is not None


# -- the black-box action monitors, on windows worked by hand --------------------------------------

def _monitor(name: str, actions: np.ndarray, states: np.ndarray | None = None, **params) -> np.ndarray:
    """``name`` fitted on smooth successes (dead bands near 0), scoring one rollout of these actions."""
    train = make_case(seed=0).successes()
    detector = make_detector(name, window=5, **params).fit(train, seed=0)
    (rollout,) = list(make_case(seed=1, n=1, length=len(actions)))
    rollout = rollout.replace(actions=actions, obs_state=actions.copy() if states is None else states)
    return detector.score(RolloutSet([rollout]))[0]


def test_the_action_monitors_score_windows_as_defined():
    steps = np.arange(12, dtype=np.float64)[:, None]
    zigzag = np.hstack([(-1.0) ** steps, steps, 2 * steps])  # dimension 0 reverses at every step, the others never
    reversal = _monitor("action-reversal", zigzag)
    assert np.isnan(reversal[:4]).all() and np.allclose(reversal[4:], 1 / 3)  # first full window at t = W - 1
    assert np.allclose(_monitor("action-reversal", zigzag, dims=[1, 2])[4:], 0.0)
    cubic = np.hstack([steps ** 3, steps ** 2, steps])  # Δ³(t³) = 6 everywhere, Δ³(t²) = Δ³(t) = 0
    assert np.allclose(_monitor("action-jerk", cubic)[4:], 2.0)
    still = np.vstack([np.cumsum(np.ones((6, 3)), axis=0), np.full((6, 3), 6.0)])  # moves, then stops at t = 5
    stall = _monitor("action-stall", still)
    assert np.allclose(stall[4:], [0, 0, 0.25, 0.5, 0.75, 1, 1, 1])  # the share of still steps in the window
    moving_state = np.cumsum(np.ones((12, 3)), axis=0)  # the action stops but the state still moves: no stall
    assert np.allclose(_monitor("action-stall", still, moving_state)[4:], 0.0)


def test_the_reversal_rate_is_bound_to_its_robots_action_size_and_jerk_and_stall_are_not():
    """Reversal reads a dead band per action dimension: another robot's actions are n/a, in batch and streamed,
    also after a save and load; jerk and stall score them (the crash a cross-embodiment protocol once hit)."""
    from harness.contracts import step_records

    train = make_case(seed=0)
    other = RolloutSet(r.replace(actions=np.hstack([r.actions, r.actions[:, :2]])) for r in make_case(seed=1, n=3))
    wider, trained = other.shape("actions")[0], train.shape("actions")[0]
    reversal = make_detector("action-reversal", window=5).fit(train, seed=0)
    with pytest.raises(NotApplicableError, match=rf"n/a: actions dims {trained} vs {wider}: ReversalMonitor"):
        reversal.score(other)
    reloaded = make_detector("action-reversal", window=5)
    reloaded.set_state(reversal.get_state())
    stream = reloaded.monitor()
    with pytest.raises(NotApplicableError, match=rf"fitted on actions of shape \({trained},\).*shape \({wider},\)"):
        stream.update(step_records(list(other)[0])[0])
    for name in ("action-jerk", "action-stall"):
        scores = make_detector(name, window=5).fit(train, seed=0).score(other)
        assert all(np.isfinite(s[4:]).all() for s in scores)


def test_an_action_monitor_refuses_a_window_too_short_for_its_differences():
    with pytest.raises(ValueError, match="action-jerk needs a window of at least 4 steps, got 3"):
        make_detector("action-jerk", window=3)
    with pytest.raises(NotApplicableError, match="learns its dead bands from training successes"):
        make_detector("action-reversal").fit(make_case(seed=0).failures())
