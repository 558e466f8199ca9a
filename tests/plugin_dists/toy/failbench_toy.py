"""Registration module of the toy plugin: light, names its classes as strings."""

from harness.plugins import PluginSpec, hookimpl


@hookimpl
def failbench_register_detectors():
    return [PluginSpec("toy-distance", "failbench_toy_impl:DistanceToSuccess", requires=("action_emb",),
                       summary="distance of the action embedding to the mean successful one")]


@hookimpl
def failbench_register_envs():
    return [PluginSpec("toy:line", "failbench_toy_impl:LinePlugin", dependencies=("gymnasium",),
                       summary="move a point to a goal on a line")]


@hookimpl
def failbench_register_policies():
    return [PluginSpec("toy-policy", "failbench_toy_impl:GreedyPolicy", summary="proportional controller"),
            PluginSpec("toy-needs-missing", "failbench_toy_impl:GreedyPolicy",
                       dependencies=("a_module_that_is_not_installed",))]
