from harness.plugins import PluginSpec, hookimpl


@hookimpl
def failbench_register_detectors():
    return [PluginSpec("toy-distance", "failbench_clash:Other")]
