"""Built-in detector plugins, registered through the ``failbench`` entry-point group like any third-party plugin.

This module stays light: classes are named as strings and imported when made. Each detector's results are
keyed by its own module's source and that of the helpers beside it that it uses (``PluginSpec.code``: the
density models, STAC's native rule, the step logistic regression; the harness code they use is keyed by
failbench itself), so editing one baseline reruns that baseline's cells only.
"""

from __future__ import annotations

import dataclasses

from harness.info.metrics import METRICS, SPECS
from harness.plugins import PluginSpec, hookimpl
from harness.provenance import target_module

#: The helper modules beside a detector's own that its scores depend on (part of its cells' code hash).
_HELPERS = {"plugins.detectors.fiper": ("plugins.detectors.density",),
            "plugins.detectors.fail_detect": ("plugins.detectors.density",),
            "plugins.detectors.stac": ("plugins.detectors.native",),
            "plugins.detectors.logreg": ("plugins.detectors.step_logreg",)}
_INFO = "plugins.detectors.info:TriInfoDetector"
_LOGREG = "plugins.detectors.logreg:LogRegDetector"
_FIELDS = ("state_emb", "action_emb")
_DEPS = ("torch", "numba")
#: Out-of-distribution protocols (ood_params): every learned network at hidden size 32, and the projections
#: of an unseen source refitted on its own rollouts, label-free.
_SMALL = {"hidden_size": 32}
_UNSEEN = {"unseen_source": "fit"}
_INFO_OOD = {**_SMALL, **_UNSEEN}


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    specs = [
        PluginSpec("tri-info", _INFO, requires=_FIELDS, dependencies=_DEPS, floor="tri-info-summary",
                   floor_match=("metrics",), ood_params=_INFO_OOD,
                   summary="Tri-Info: H(A), I(A;A'), I(S,S';A) on a VAE projection, GRUs, chosen fusion"),
        PluginSpec("tri-info-8", _INFO, requires=_FIELDS, dependencies=_DEPS, defaults={"metrics": METRICS},
                   ood_params=_INFO_OOD, summary="all eight information metrics, GRUs, chosen fusion"),
        PluginSpec("logreg", _LOGREG, requires=_FIELDS, dependencies=_DEPS, ood_params=_UNSEEN,
                   summary="memoryless logistic regression on per-step metrics (default: the triplet)"),
        PluginSpec("tri-info-summary", _LOGREG, requires=_FIELDS, dependencies=_DEPS, defaults={"summary": True},
                   ood_params=_UNSEEN,
                   summary="tri-info's floor: logistic regression on a running mean/min/max/std of its signals"),
    ]
    specs += [PluginSpec(f"info:{metric}", _INFO, requires=_FIELDS, dependencies=_DEPS,
                         defaults={"metrics": (metric,), "fusion": "late"}, ood_params=_INFO_OOD,
                         summary=f"{SPECS[metric].quantity} alone, one GRU")
              for metric in METRICS]
    return [dataclasses.replace(spec, code=_code(spec)) for spec in specs + _baselines()]


def _code(spec: PluginSpec) -> tuple[str, ...]:
    """The detector's own module and the helpers beside it that it uses."""
    module = target_module(spec.target)
    return (module, *_HELPERS.get(module, ()))


@hookimpl
def failbench_register_report_sections() -> list[PluginSpec]:
    return [PluginSpec("tri-info-studies", "plugins.detectors.report:TriInfoSection", dependencies=("numba",),
                       summary="Tri-Info's metric-set ablation, GRU against LogReg, W and k sweeps, metric "
                               "correlations per store")]


_ACTION_SCORE_SUMMARIES = {
    "var": "trace of the window covariance of the action embeddings, one GRU",
    "knn": "mean k-NN distance of the action embeddings within the window, one GRU",
    "cos": "1 - mean cosine similarity of consecutive action embeddings, one GRU",
    "grad": "mean L1 temporal difference of the action embeddings, one GRU",
}


def _baselines() -> list[PluginSpec]:
    safe, chunk, stac = "plugins.detectors.safe:SafeDetector", "plugins.detectors.scores:ChunkScoreDetector", \
        "plugins.detectors.stac:StacDetector"
    fail_detect = "plugins.detectors.fail_detect:FailDetectDetector"
    chunks, torch = ("sampled_chunks",), ("torch",)
    specs = [
        PluginSpec("safe-mlp", safe, requires=("latent",), dependencies=torch, defaults={"architecture": "mlp"},
                   ood_params=_SMALL,
                   summary="SAFE-MLP: per-step MLP on the latent, cumulative sum of sigmoids"),
        PluginSpec("safe-lstm", safe, requires=("latent",), dependencies=torch, ood_params=_SMALL,
                   defaults={"architecture": "lstm", "learning_rate": 3e-4, "epochs": 50},
                   summary="SAFE-LSTM: causal LSTM on the latent, per-step failure probability"),
        PluginSpec("stac", stac, requires=chunks, dependencies=("numba",),
                   summary="STAC: cumulative MMD between overlapping sampled chunks of consecutive calls"),
        PluginSpec("stac-single", stac, requires=chunks, dependencies=("numba",), defaults={"variant": "stac-single"},
                   summary="STAC on the executed chunks only: cumulative mean L2 gap on the overlap"),
        PluginSpec("gru-stac", chunk, requires=chunks, dependencies=_DEPS, defaults={"signal": "stac"},
                   ood_params=_SMALL,
                   summary="the per-call STAC MMD as a signal, one GRU"),
        PluginSpec("fiper-ace", chunk, requires=chunks, dependencies=_DEPS, defaults={"signal": "ace"},
                   ood_params=_SMALL,
                   summary="FIPER's action-chunk entropy as a signal, one GRU"),
        PluginSpec("fiper", "plugins.detectors.fiper:FiperDetector", requires=("state_emb", "sampled_chunks"),
                   dependencies=_DEPS, ood_params=_SMALL,
                   summary="FIPER: RND-OE on the state embedding AND windowed ACE, CP on successes"),
        PluginSpec("fail-detect", fail_detect, requires=("state_emb",), dependencies=torch, ood_params=_SMALL,
                   summary="FAIL-Detect logpZO: flow-matching density of the state embedding, successes only"),
        PluginSpec("fail-detect-rnd", fail_detect, requires=("state_emb",), dependencies=torch, ood_params=_SMALL,
                   defaults={"kind": "rnd"}, summary="FAIL-Detect RND on state embedding and action, successes only"),
    ]
    monitors = "plugins.detectors.action_monitors"
    specs += [
        PluginSpec("action-reversal", f"{monitors}:ReversalMonitor", requires=("actions",),
                   summary="black-box: rate of direction reversals of the executed actions over a window"),
        PluginSpec("action-jerk", f"{monitors}:JerkMonitor", requires=("actions",),
                   summary="black-box: RMS third difference (jerk) of the executed actions over a window"),
        PluginSpec("action-stall", f"{monitors}:StallMonitor", requires=("actions", "obs_state"),
                   summary="black-box: share of steps in a window where actions and state stay still"),
    ]
    references = "plugins.detectors.references"
    specs += [
        PluginSpec("oracle", f"{references}:OracleDetector", requires=("obs_state",), dependencies=_DEPS,
                   reference="ceiling",
                   summary="ceiling, not deployable: one GRU over the privileged obs_state (arm, object, goal)"),
        PluginSpec("chance", f"{references}:ChanceDetector", requires=("actions",), reference="floor",
                   summary="floor: i.i.d. uniform scores seeded per episode, no information"),
    ]
    specs += [PluginSpec(name, "plugins.detectors.scores:ActionScoreDetector", requires=("action_emb",),
                         dependencies=_DEPS, defaults={"signal": name}, ood_params=_SMALL, summary=summary)
              for name, summary in _ACTION_SCORE_SUMMARIES.items()]
    return specs
