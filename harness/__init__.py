"""failbench: a plugin-based benchmark harness for predicting failures of robot policies.

The entry points mirror gymnasium's ``make``::

    import harness
    harness.registered("detectors")            # ids that can be made
    detector = harness.make_detector("tri-info", window=30)
    env = harness.make_env("pybullet:pick_cube", seed=0)
    policy = harness.make_policy("lerobot-act", checkpoint="ckpt/")

Plugins are found lazily through the ``failbench`` entry-point group
(see :mod:`harness.plugins`); heavy dependencies load only when used.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from harness.plugins import PluginSpec
from harness.settings import apply_offline_defaults

apply_offline_defaults()

try:
    __version__ = version("failbench")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["PluginSpec", "__version__", "make_detector", "make_env", "make_policy", "monitor", "register",
           "registered", "train_policy"]


def _registry():  # imported lazily so `import harness` stays cheap
    from harness.registry import default_registry

    return default_registry()


def make_detector(detector_id: str, /, **params: Any) -> Any:
    """A new, unfitted detector registered as ``detector_id``, built with ``params``."""
    return _registry().make("detectors", detector_id, **params)


def make_env(env_id: str, /, **options: Any) -> Any:
    """A ``gymnasium.Env`` for ``env_id`` (``simulator:Task``); ``seed`` and simulator options are keywords."""
    return _registry().make("envs", env_id, **options)


def make_policy(policy_id: str, /, **options: Any) -> Any:
    """A policy registered as ``policy_id``, built with ``options``."""
    return _registry().make("policies", policy_id, **options)


def monitor(detector: Any, calibration: Any, alpha: float, horizon: int, **options: Any) -> Any:
    """A calibrated online monitor of a fitted detector: ``update(StepRecord)`` reports score, threshold, alarm
    and alarmed (:func:`harness.online.monitor`, which documents the four)."""
    from harness.online import monitor as calibrated_monitor

    return calibrated_monitor(detector, calibration, alpha, horizon, **options)


def train_policy(policy_id: str, env_id: str | list[str], out: Any, /, **options: Any) -> Any:
    """Record demonstrations in ``env_id`` and train ``policy_id`` into the new checkpoint folder ``out``, with
    the trainer its plugin declares (``PluginSpec.trainer``); ``failbench train-policy`` calls this. A list of
    env ids trains one multitask policy on all of them (``--env`` repeated).

    The built-in LeRobot policies take ``demos``, ``steps``, ``batch_size``, ``seed``, ``obs_mode``,
    ``overrides`` (LeRobot config fields), ``demo_noise`` (``{"std", "correlation_steps"}`` of noise on the
    expert's executed actions), ``ema_decay`` (save the weights' moving average), ``continue_from`` and
    ``progress(stage, done, total, loss)``, and return what was trained
    (``demos``, ``demo_frames``, ``steps``, ``final_loss``).
    """
    return _registry().trainer(policy_id)(policy_id, env_id, out, **options)


def registered(kind: str) -> list[str]:
    """Sorted ids that can be made, for ``kind`` in ``"detectors"``, ``"envs"``, ``"policies"``,
    ``"report_sections"``."""
    return _registry().ids(kind)


def register(kind: str, plugin_id: str, target: Any, **spec_fields: Any) -> None:
    """Register a plugin at run time, like ``gymnasium.register``.

    ``target`` is a factory or a ``"module:attribute"`` string; ``spec_fields``
    are the other :class:`PluginSpec` fields (``requires``, ``summary``, ...).
    """
    _registry().register(kind, PluginSpec(plugin_id, target, **spec_fields))
