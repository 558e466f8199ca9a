"""Wall time of a small protocol matrix, local against Ray, and the signal cache's speed-up on a rerun.

The matrix: 5 detectors (tri-info, var, stac, safe-mlp, fail-detect at their default sizes) x 3 protocols
(in-domain, cross-model, sim-to-real) x 3 seeds = 45 cells on 200 stored synthetic rollouts (60-80 steps,
64-d state and action embeddings, 8 sampled chunks per call). Slow-marked: one round each, run with
``pytest benchmarks/test_matrix_bench.py -m slow --benchmark-only``.

* ``local-2-workers`` and ``ray-2-workers``: a cold run (empty signal cache, new run directory).
* ``local-warm-cache``: the same cells into a new run directory with the signal cache already filled.
"""

from __future__ import annotations

import pytest

from harness.data import RolloutStore
from harness.data.synthetic import make_synthetic_rollouts
from harness.protocols import load_matrix, load_results, run_matrix

pytestmark = pytest.mark.slow

MATRIX = """
name = "bench"
seeds = [0, 1, 2]
alphas = [0.1]
[stores]
main = "{store}"
[[protocols]]
name = "id"
kind = "in-domain"
store = "main"
source = {{ policy = "a", domain = "sim/maniskill" }}
[[protocols]]
name = "a-to-b"
kind = "cross-model"
store = "main"
source = {{ policy = "a", domain = "sim/maniskill" }}
target = {{ policy = "b" }}
[[protocols]]
name = "ms-to-pb"
kind = "sim-to-real"
store = "main"
source = {{ policy = "a", domain = "sim/maniskill" }}
target = {{ domain = "sim/pybullet" }}
[[detectors]]
id = "tri-info"
[[detectors]]
id = "var"
[[detectors]]
id = "stac"
[[detectors]]
id = "safe-mlp"
[[detectors]]
id = "fail-detect"
"""


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    root = tmp_path_factory.mktemp("matrix-bench")
    store = RolloutStore(root / "store", create=True)
    shape = {"length": (60, 80), "state_emb_dim": 64, "action_emb_dim": 64, "n_samples": 8, "chunk_horizon": 8,
             "exec_horizon": 4, "env": "sim:pick"}
    store.extend(make_synthetic_rollouts(100, seed=0, policy="a", domain="sim/maniskill", id_prefix="a", **shape))
    store.extend(make_synthetic_rollouts(50, seed=1, policy="b", domain="sim/maniskill", id_prefix="b", **shape))
    store.extend(make_synthetic_rollouts(50, seed=2, policy="a", domain="sim/pybullet", id_prefix="p", **shape))
    path = root / "matrix.toml"
    path.write_text(MATRIX.format(store=root / "store"))
    return load_matrix(path), root


def _run(benchmark, matrix, root, name, monkeypatch, *, executor="local", warm=False):
    parsed, _ = matrix
    cache = root / f"cache-{name}"
    monkeypatch.setenv("FAILBENCH_CACHE", str(cache))
    if warm:
        run_matrix(parsed, root / f"{name}-fill", workers=2)
    counter = iter(range(100))

    def once():
        return run_matrix(parsed, root / f"{name}-{next(counter)}", executor=executor, workers=2)

    summary = benchmark.pedantic(once, rounds=1, iterations=1)
    assert summary.total == 45 and summary.counts.get("error", 0) == 0
    results = load_results(root / f"{name}-0")
    benchmark.extra_info["cells"] = summary.counts
    benchmark.extra_info["signal_cache_hits"] = sum((r.signal_cache or {}).get("hits", 0) for r in results)
    benchmark.extra_info["signal_cache_misses"] = sum((r.signal_cache or {}).get("misses", 0) for r in results)
    return results


@pytest.mark.benchmark(group="matrix")
def test_local_2_workers(benchmark, matrix, monkeypatch):
    _run(benchmark, matrix, matrix[1], "local", monkeypatch)


@pytest.mark.benchmark(group="matrix")
def test_ray_2_workers(benchmark, matrix, monkeypatch):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        _run(benchmark, matrix, matrix[1], "ray", monkeypatch, executor="ray")
    finally:
        ray.shutdown()


@pytest.mark.benchmark(group="matrix")
def test_local_warm_cache(benchmark, matrix, monkeypatch):
    results = _run(benchmark, matrix, matrix[1], "warm", monkeypatch, warm=True)
    tri_info = [r for r in results if r.detector == "tri-info" and r.ok]
    assert tri_info and all(r.signal_cache["misses"] == 0 for r in tri_info)
