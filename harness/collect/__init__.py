"""Episode collection: run one episode of an environment with a policy, or many in crash-isolated worker processes.

This package is generic: environments are reached only through
:func:`harness.make_env`, policies are built by picklable factories, and
results are plain arrays. :mod:`harness.collect.collector` turns them into
rollouts in a RolloutStore, resumably (``failbench collect``), on worker
processes or Ray (:mod:`harness.collect.ray_executor`).
"""

from harness.collect.episode import EpisodeResult, EpisodeSpec, Policy, PolicyFactory, expert_policy, run_episode
from harness.collect.pool import EnvCache, EpisodePool, ErrorSummary, summarize_errors

__all__ = ["EnvCache", "EpisodePool", "EpisodeResult", "EpisodeSpec", "ErrorSummary", "Policy", "PolicyFactory",
           "expert_policy", "run_episode", "summarize_errors"]
