"""The registration module failbench loads through the entry point; it only names the detector's class."""

from harness.plugins import PluginSpec, hookimpl


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    return [PluginSpec("action-jerk", "failbench_example.detector:ActionJerk", requires=("action_emb",),
                       summary="running mean of the action-embedding change, z-scored on successes")]
