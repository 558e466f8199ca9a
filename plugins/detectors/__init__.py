"""Built-in detector plugins, registered through the ``failbench`` entry-point group like any third-party plugin.

This module stays light: classes are named as strings and imported when made. Each detector's results are
keyed by its own module's source (``PluginSpec.code``; the harness code they use is keyed by failbench itself),
so editing one baseline reruns that baseline's cells only.
"""

from __future__ import annotations

import dataclasses

from harness.info.metrics import METRICS, SPECS
from harness.plugins import PluginSpec, hookimpl
from harness.provenance import target_module

_INFO = "plugins.detectors.info:TriInfoDetector"
_LOGREG = "plugins.detectors.logreg:LogRegDetector"
_FIELDS = ("state_emb", "action_emb")
_DEPS = ("torch", "numba")


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    specs = [
        PluginSpec("tri-info", _INFO, requires=_FIELDS, dependencies=_DEPS, floor="tri-info-summary",
                   summary="Tri-Info: H(A), I(A;A'), I(S,S';A) on a VAE projection, one GRU each, mean fusion"),
        PluginSpec("tri-info-8", _INFO, requires=_FIELDS, dependencies=_DEPS, defaults={"metrics": METRICS},
                   summary="all eight information metrics, one GRU each, mean fusion"),
        PluginSpec("logreg", _LOGREG, requires=_FIELDS, dependencies=_DEPS,
                   summary="memoryless logistic regression on per-step metrics (default: the triplet)"),
        PluginSpec("tri-info-summary", _LOGREG, requires=_FIELDS, dependencies=_DEPS, defaults={"summary": True},
                   summary="tri-info's floor: logistic regression on a running mean/min/max/std of its signals"),
    ]
    specs += [PluginSpec(f"info:{metric}", _INFO, requires=_FIELDS, dependencies=_DEPS,
                         defaults={"metrics": (metric,)}, summary=f"{SPECS[metric].quantity} alone, one GRU")
              for metric in METRICS]
    return [dataclasses.replace(spec, code=(target_module(spec.target),)) for spec in specs + _baselines()]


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
                   summary="SAFE-MLP: per-step MLP on the latent, cumulative sum of sigmoids"),
        PluginSpec("safe-lstm", safe, requires=("latent",), dependencies=torch,
                   defaults={"architecture": "lstm", "learning_rate": 3e-4, "epochs": 50},
                   summary="SAFE-LSTM: causal LSTM on the latent, per-step failure probability"),
        PluginSpec("stac", stac, requires=chunks, dependencies=("numba",),
                   summary="STAC: cumulative MMD between overlapping sampled chunks of consecutive calls"),
        PluginSpec("stac-single", stac, requires=chunks, dependencies=("numba",), defaults={"variant": "stac-single"},
                   summary="STAC on the executed chunks only: cumulative mean L2 gap on the overlap"),
        PluginSpec("gru-stac", chunk, requires=chunks, dependencies=_DEPS, defaults={"signal": "stac"},
                   summary="the per-call STAC MMD as a signal, one GRU"),
        PluginSpec("fiper-ace", chunk, requires=chunks, dependencies=_DEPS, defaults={"signal": "ace"},
                   summary="FIPER's action-chunk entropy as a signal, one GRU"),
        PluginSpec("fiper", "plugins.detectors.fiper:FiperDetector", requires=("state_emb", "sampled_chunks"),
                   dependencies=_DEPS, summary="FIPER: RND-OE on the state embedding AND windowed ACE, CP on successes"),
        PluginSpec("fail-detect", fail_detect, requires=("state_emb",), dependencies=torch,
                   summary="FAIL-Detect logpZO: flow-matching density of the state embedding, successes only"),
        PluginSpec("fail-detect-rnd", fail_detect, requires=("state_emb",), dependencies=torch,
                   defaults={"kind": "rnd"}, summary="FAIL-Detect RND on state embedding and action, successes only"),
    ]
    specs += [PluginSpec(name, "plugins.detectors.scores:ActionScoreDetector", requires=("action_emb",),
                         dependencies=_DEPS, defaults={"signal": name}, summary=summary)
              for name, summary in _ACTION_SCORE_SUMMARIES.items()]
    return specs
