"""Built-in detector plugins, registered through the ``failbench`` entry-point group like any third-party plugin.

This module stays light: classes are named as strings and imported when made.
"""

from __future__ import annotations

from harness.info.metrics import METRICS, SPECS
from harness.plugins import PluginSpec, hookimpl

_INFO = "plugins.detectors.info:TriInfoDetector"
_FIELDS = ("state_emb", "action_emb")
_DEPS = ("torch", "numba")


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    specs = [
        PluginSpec("tri-info", _INFO, requires=_FIELDS, dependencies=_DEPS,
                   summary="Tri-Info: H(A), I(A;A'), I(S,S';A) on a VAE projection, one GRU each, mean fusion"),
        PluginSpec("tri-info-8", _INFO, requires=_FIELDS, dependencies=_DEPS, defaults={"metrics": METRICS},
                   summary="all eight information metrics, one GRU each, mean fusion"),
        PluginSpec("logreg", "plugins.detectors.logreg:LogRegDetector", requires=_FIELDS, dependencies=_DEPS,
                   summary="memoryless logistic regression on per-step metrics (default: the triplet)"),
    ]
    specs += [PluginSpec(f"info:{metric}", _INFO, requires=_FIELDS, dependencies=_DEPS,
                         defaults={"metrics": (metric,)}, summary=f"{SPECS[metric].quantity} alone, one GRU")
              for metric in METRICS]
    return specs
