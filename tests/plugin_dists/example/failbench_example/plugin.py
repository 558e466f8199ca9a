"""The registration module failbench loads through the entry point; it names classes, imported when used."""

from harness.plugins import PluginSpec, hookimpl


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    return [PluginSpec("action-jerk", "failbench_example.detector:ActionJerk", requires=("action_emb",),
                       summary="running mean of the action-embedding change, z-scored on successes")]


@hookimpl
def failbench_register_report_sections() -> list[PluginSpec]:
    return [PluginSpec("action-jerk-smoothing", "failbench_example.report:SmoothingStudy",
                       summary="action-jerk's AUC against its smoothing")]
