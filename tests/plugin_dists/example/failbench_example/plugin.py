"""The registration module failbench loads through the entry point; it names classes, imported when used."""

from harness.plugins import PluginSpec, hookimpl


@hookimpl
def failbench_register_detectors() -> list[PluginSpec]:
    return [PluginSpec("embedding-jerk", "failbench_example.detector:EmbeddingJerk", requires=("action_emb",),
                       summary="running mean of the action-embedding change, z-scored on successes")]


@hookimpl
def failbench_register_report_sections() -> list[PluginSpec]:
    return [PluginSpec("embedding-jerk-smoothing", "failbench_example.report:SmoothingStudy",
                       summary="embedding-jerk's AUC against its smoothing")]
